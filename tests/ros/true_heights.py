"""Helper for the rostests that kill a process: every drone's true height from the sim's mocap
(/vicon/cf<i>/cf<i>), stamped with this process's monotonic clock (the sim's clock too)."""
import threading
import time

import rospy
from geometry_msgs.msg import TransformStamped

from dandelion.ros import contract


class TrueHeights:
    def __init__(self, names):
        self.lock = threading.Lock()
        self.z = {n: [] for n in names}      # (monotonic s, true z m)
        self.subs = [rospy.Subscriber(contract.vicon_topic(n), TransformStamped, self._on_pose, n, queue_size=50)
                     for n in names]

    def _on_pose(self, m, n):
        with self.lock:
            self.z[n].append((time.monotonic(), m.transform.translation.z))

    def now(self, n):
        with self.lock:
            return self.z[n][-1][1] if self.z[n] else float("nan")

    def between(self, n, t0, t1):
        with self.lock:
            return [z for t, z in self.z[n] if t0 < t < t1]
