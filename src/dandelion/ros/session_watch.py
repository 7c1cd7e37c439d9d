"""Follow a running session from the contract topics and print it as it happens (`python -m dandelion.demo`).

watch_session(master_uri, alive, t0, timeout_s) waits for the master, joins it as an anonymous node, prints
the swarm's state transitions, the contacts and the haptic patterns played, and returns once the session has
ended (the swarm back in IDLE after a LAND; with several hands, every hand's session) or timeout_s after t0
(time.monotonic()). alive() says whether the launch is still running; when it is not, RuntimeError. Returns
(ended, the state sequence seen).
"""
import time

from dandelion.ros import contract


class Printer:
    """Prints what happens, as it happens, from the contract topics."""

    def __init__(self, t0):
        import rospy
        from dandelion.msg import Contact, HapticsPlayed, SwarmState
        self.t0 = t0
        self.sequence = []        # the default hand's states (SwarmState.state)
        self.hand_sequences = {}  # with more than one hand: each hand's, by name
        self.last = None
        self.contacts = 0
        self.played = 0
        rospy.Subscriber(contract.STATE, SwarmState, self.on_state, queue_size=10)
        rospy.Subscriber(contract.CONTACT, Contact, self.on_contact, queue_size=20)
        rospy.Subscriber(contract.HAPTICS_PLAYED, HapticsPlayed, self.on_played, queue_size=20)

    def t(self):
        return time.monotonic() - self.t0

    def on_state(self, m):
        self.last = m
        several = len(m.hands) > 1  # then each hand's session is printed, by name
        for h in (m.hands if several else ()):
            self._transition(self.hand_sequences.setdefault(h.name, []), h.state, h.last_event, f"{h.name}: ")
        self._transition(self.sequence, m.state, m.last_event, None if several else "")

    def _transition(self, seq, state, event, label):
        """Append ``state`` to ``seq`` when it changed, and print it (``label`` None: not printed)."""
        if seq and seq[-1] == state:
            return
        seq.append(state)
        if label is not None:
            extra = f" ({event})" if event else ""
            print(f"[{self.t():6.1f} s] state {label}{state}{extra}", flush=True)

    def on_contact(self, m):
        self.contacts += 1
        what = "BEGIN" if m.event == 0 else "END  "
        print(f"[{self.t():6.1f} s]   contact {what} surface={m.surface} direction={m.direction or '(velocity)'}",
              flush=True)

    def on_played(self, m):
        self.played += 1
        onsets = ", ".join(f"{f}@{o:.2f}s" for f, o in zip(m.fingers, m.sent_onset_s))
        print(f"[{self.t():6.1f} s]   haptics {m.pattern or '(refused)'}: {m.texture} {m.freq_hz:g} Hz, "
              f"{m.direction}, {m.actuator_mode}; onsets {onsets}", flush=True)

    def done(self):
        return session_ended(self.sequence, self.hand_sequences)


def session_ended(sequence, hand_sequences):
    """The session has ended: the swarm flew, landed and is back in IDLE (``sequence``, the default hand's
    states). With several hands (``hand_sequences``, each hand's states by name), every hand: each one that
    flew has landed and is in IDLE, one that never left IDLE is still there, and at least one flew (the default
    hand's session ending alone may leave the other hand's drones in the air)."""
    if not hand_sequences:
        return ended(sequence)
    seqs = list(hand_sequences.values())
    return any(ended(s) for s in seqs) and all(ended(s) or s == ["IDLE"] for s in seqs)


def ended(s):
    """A state sequence that took off, landed and came back to IDLE."""
    return len(s) >= 3 and s[-1] == "IDLE" and "LAND" in s and s.index("LAND") > 0


def watch_session(master_uri, alive, t0, timeout_s, master_timeout_s=60.0):
    import rosgraph
    import rospy
    while not rosgraph.is_master_online(master_uri):
        if not alive():
            raise RuntimeError("the launch exited before its master came up")
        if time.monotonic() - t0 > master_timeout_s:
            raise RuntimeError(f"roscore did not come up in {master_timeout_s:.0f} s")
        time.sleep(0.2)
    rospy.init_node("demo", anonymous=True, disable_signals=True)
    p = Printer(t0)
    while time.monotonic() - t0 < timeout_s:
        if not alive():
            raise RuntimeError("the launch exited during the session")
        if p.done():
            return True, p.sequence
        time.sleep(0.1)
    return False, p.sequence


def shutdown(reason):
    """Leave the master (if this process joined it)."""
    import rospy
    rospy.signal_shutdown(reason)
