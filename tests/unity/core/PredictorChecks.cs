// The prediction rules (Runtime/Core/ContactPredictor.cs) under Mono, one line per case:
//   <case>: <result> [<result> ...]   with a result "Kind surface time_to_contact_s" or a bool.
// tests/unity/test_unity_core.py compiles this with the package's Core and messages and compares the lines.
using System;
using System.Globalization;
using Dandelion.Unity;

public static class PredictorChecks
{
    private static string S(ContactChange c) =>
        string.Format(CultureInfo.InvariantCulture, "{0}/{1}/{2:F3}", c.Kind, c.Surface ?? "", c.TimeToContactS);

    private static void Line(string name, params object[] results)
    {
        var parts = new string[results.Length];
        for (int i = 0; i < results.Length; i++)
            parts[i] = results[i] is ContactChange c ? S(c) : Convert.ToString(results[i], CultureInfo.InvariantCulture);
        Console.WriteLine(name + ": " + string.Join(" ", parts));
    }

    private static ContactPredictor NearSponge()
    {
        var p = new ContactPredictor();  // 0.15 s ahead, 0.05 m/s
        p.Near(10, 20, "sponge");
        return p;
    }

    public static int Main()
    {
        var p = NearSponge();
        Line("slow", p.WantsSweep(0.04f), p.Swept(0.04f, 20, 0.001f), p.WantsSweep(0.05f));
        p = NearSponge();
        Line("too_far_then_close", p.SweepDistanceM(0.4f), p.Swept(0.4f, 20, 0.08f), p.Swept(0.4f, 20, 0.04f));
        Line("once_per_approach", p.WantsSweep(0.4f), p.Swept(0.4f, 20, 0.02f));
        p = NearSponge();
        Line("other_collider_or_none", p.Swept(0.4f, 21, 0.01f), p.Swept(0.4f, ContactPredictor.NoTarget, 0.01f));
        Line("overlapping_or_bad", p.Swept(0.4f, 20, 0f), p.Swept(0.4f, 20, float.NaN), p.Swept(float.NaN, 20, 0.01f),
             p.Swept(float.PositiveInfinity, 20, 0.01f), p.Swept(-0.4f, 20, 0.01f));
        p = new ContactPredictor();
        p.Near(10, ContactPredictor.NoTarget, "");
        Line("volume_without_target", p.WantsSweep(0.4f), p.Far(10));
        p = new ContactPredictor();
        Line("not_near", p.WantsSweep(0.4f), p.Far(10));
        p = new ContactPredictor(0f, 0.05f);
        p.Near(10, 20, "sponge");
        Line("predict_ahead_zero", p.WantsSweep(1f));
        p = new ContactPredictor();
        p.Near(10, 20, "Untagged");
        Line("untagged_target", p.Swept(0.4f, 20, 0.02f));

        p = NearSponge();
        p.Swept(0.4f, 20, 0.04f);
        Line("left_untouched_cancels", p.Far(11), p.Predicted, p.Far(10), p.Predicted, p.Far(10));
        p = NearSponge();
        ContactChange predicted = p.Swept(0.4f, 20, 0.04f);
        p.Observe(predicted);  // its own predicted BEGIN is no touch
        p.Observe(new ContactChange(ContactKind.Begin, "wood"));  // another surface is no touch of the sponge
        Line("own_prediction_or_other_surface_no_touch", p.Far(10));
        p = NearSponge();
        p.Swept(0.4f, 20, 0.04f);
        p.Observe(new ContactChange(ContactKind.Begin, "sponge"));
        Line("touched_no_cancel", p.WantsSweep(0.4f), p.Far(10));
        p = NearSponge();
        p.Swept(0.4f, 20, 0.04f);
        p.Observe(new ContactChange(ContactKind.Begin, "sponge"));
        p.Observe(new ContactChange(ContactKind.End, "sponge"));
        Line("new_approach_after_touch", p.WantsSweep(0.4f), p.Swept(0.4f, 20, 0.02f), p.Far(10));
        p = NearSponge();
        p.Observe(new ContactChange(ContactKind.Begin, "sponge"));
        Line("already_touching", p.WantsSweep(0.4f), p.Swept(0.4f, 20, 0.02f));
        p = NearSponge();
        p.Swept(0.4f, 20, 0.04f);
        Line("other_volume_cancels", p.Near(30, 40, "wood"), p.Swept(0.4f, 40, 0.02f), p.Far(10), p.Far(30));
        p = NearSponge();
        p.Swept(0.4f, 20, 0.04f);
        Line("clear", p.Clear(), p.Clear(), p.WantsSweep(0.4f));
        p = NearSponge();
        Line("reenter_volume", p.Swept(0.4f, 20, 0.04f), p.Far(10), p.Near(10, 20, "sponge"), p.Swept(0.4f, 20, 0.04f));

        var msg = ContactMessages.Build(new ContactChange(ContactKind.Begin, "sponge", 0.1f), 0.4, 0, 0, null, DateTime.UtcNow);
        var end = ContactMessages.Build(new ContactChange(ContactKind.End, "sponge", 0.1f), 0.4, 0, 0, null, DateTime.UtcNow);
        string refused = "";
        foreach (float bad in new[] { -0.1f, float.NaN, float.PositiveInfinity })
        {
            try { ContactMessages.Build(new ContactChange(ContactKind.Begin, "sponge", bad), 0, 0, 0, null, DateTime.UtcNow); }
            catch (ArgumentException) { refused += "refused "; }
        }
        Line("message", msg.@event, msg.time_to_contact_s, end.@event, end.time_to_contact_s, refused.Trim());
        return 0;
    }
}
