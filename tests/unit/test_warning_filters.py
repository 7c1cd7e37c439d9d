"""dandelion's processes print their own deprecation warnings and hide other packages' (rospy's notifyAll()
ones above all), even after cflib, whose import turns every DeprecationWarning on for the whole process.
Each case runs in a fresh interpreter, since pytest manages the filters of its own process."""
import subprocess
import sys
import textwrap


def run(code):
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stderr


WARN = """
import warnings
def warn_from(module, text):
    warnings.warn_explicit(text, DeprecationWarning, module.replace(".", "/") + ".py", 7, module=module)
warn_from("rospy.impl.registration", "FOREIGN notifyAll() is deprecated")
warn_from("dandelion.core.safety", "OURS old name")
warn_from("unity_bridge.transport", "OURS-TOO old option")
"""


def test_cflib_alone_shows_every_deprecation_which_is_the_problem():
    err = run("import cflib.crtp\n" + WARN)
    assert "FOREIGN" in err      # if cflib ever stops doing this, the policy below is still right


def test_our_nodes_hide_foreign_deprecations_and_keep_ours():
    err = run("import dandelion.ros\nfrom dandelion.drivers.cflib_driver import init_cflib\ninit_cflib()\n"
              + WARN)
    assert "FOREIGN" not in err
    assert "OURS old name" in err and "OURS-TOO old option" in err


def test_import_cflib_keeps_the_filters():
    err = run("import warnings\nfrom dandelion.warning_filters import import_cflib\n"
              "before = list(warnings.filters)\nimport_cflib('cflib.crazyflie')\n"
              "assert list(warnings.filters) == before, 'cflib changed the filters'\n" + WARN)
    assert "FOREIGN" not in err   # Python's default: other modules' deprecations hidden


def test_install_is_idempotent():
    run("import warnings\nfrom dandelion import warning_filters as w\nw.install()\nn = len(warnings.filters)\n"
        "w.install(); w.install()\nassert len(warnings.filters) == n, (n, len(warnings.filters))\n")


def test_a_node_writes_each_line_at_once_into_a_pipe():
    """Without PYTHONUNBUFFERED a pipe is block-buffered: a node's first log line would wait for kilobytes
    more or for the exit. After importing dandelion.ros the line arrives while the process still runs."""
    import os
    import select
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([sys.executable, "-c", "import dandelion.ros, time; print('first line'); "
                             "time.sleep(60)"], stdout=subprocess.PIPE, env=env)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready, "nothing arrived"
        assert proc.stdout.readline() == b"first line\n"
        assert proc.poll() is None      # it came while the process was running, not at its exit
    finally:
        proc.kill()
        proc.wait()
