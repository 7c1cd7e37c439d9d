"""The study's ROS side: plays a pattern by publishing Contact BEGIN/END to the haptics node and records
what the node reports on /dandelion/haptics/played (the study tool's node is `dandelion_study`).

A presentation is `sweeps` sweeps of the pattern (PatternPlan.period_s each, from the same
haptics.yaml the node uses), then END. The surface sent is the texture name and the direction its name,
so the haptics node's surface table is not involved.
"""
import math
import time

import rospy

from dandelion.haptics import HapticsConfig, Pattern, plan_pattern
from dandelion.msg import Contact, HapticsPlayed
from dandelion.ros import contract
from dandelion.ros.haptics_node import contact_message
from dandelion.ros.waits import Inbox, wait_for_connections
from dandelion.study.protocol import Presenter, StudyError


class RosPresenter(Presenter):
    def __init__(self, cfg: HapticsConfig, sweeps: int = 2, confirm_timeout_s: float = 5.0,
                 connect_timeout_s: float = 15.0, init_node: bool = True):
        if init_node:
            rospy.init_node("dandelion_study", anonymous=True)
        self.cfg, self.sweeps, self.confirm_timeout_s = cfg, sweeps, confirm_timeout_s
        self.inbox = Inbox()
        self.cv = self.inbox.cv
        self.played = []
        self.sub = rospy.Subscriber(contract.HAPTICS_PLAYED, HapticsPlayed, self.inbox.callback(self.played.append),
                                    queue_size=50)
        self.pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=10)
        wait_for_connections([self.pub, self.sub], connect_timeout_s)
        if self.pub.get_num_connections() == 0:
            raise StudyError(f"no haptics node is listening on {contract.CONTACT} "
                             f"(start it, e.g. rosrun dandelion haptics, or use --dry-run)")
        time.sleep(0.2)     # let the reverse connection (played) settle too

    def _contact(self, event, pattern: Pattern = None):
        self.pub.publish(contact_message(event, pattern))

    def play(self, name: str) -> dict:
        pattern = Pattern.from_name(name)
        plan = plan_pattern(self.cfg, pattern.texture, pattern.direction)
        duration_s = self.sweeps * plan.period_s - plan.params.gap_s
        with self.cv:
            n = len(self.played)
        t0 = time.monotonic()
        self._contact(Contact.BEGIN, pattern)
        with self.cv:
            self.cv.wait_for(lambda: len(self.played) > n, timeout=self.confirm_timeout_s)
            msg = self.played[n] if len(self.played) > n else None
        time.sleep(max(0.0, t0 + duration_s - time.monotonic()))
        self._contact(Contact.END)
        if msg is None:
            rospy.logwarn(f"study: the haptics node did not confirm {name} within {self.confirm_timeout_s} s")
            return {"confirmed": False, "pattern": name, "duration_s": duration_s}

        def clean(xs):
            return [x if math.isfinite(x) and x >= 0 else None for x in xs]  # -1: cancelled
        return {"confirmed": msg.pattern == name, "pattern": msg.pattern, "duration_s": duration_s,
                "fingers": list(msg.fingers), "drones": list(msg.drones), "freq_hz": msg.freq_hz,
                "actuator_mode": msg.actuator_mode, "planned_onset_s": clean(msg.planned_onset_s),
                "sent_onset_s": clean(msg.sent_onset_s)}
