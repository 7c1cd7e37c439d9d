"""What the haptics rostests listen to (tests/ros/test_haptics_node.py, test_haptics_hands.py): every drone's
VibrationCommand, HapticsPlayed and /rosout, gathered under one Inbox, and a Contact publisher."""
import rospy
from rosgraph_msgs.msg import Log

from dandelion.msg import Contact, HapticsPlayed, VibrationCommand
from dandelion.ros import contract
from dandelion.ros.waits import Inbox, wait_for_connections


def listen(cls, drones):
    """On a TestCase class: inbox, cv, commands [(drone, VibrationCommand)], played, logs, subs, pub (Contact);
    returns once the publisher and the drones' and HapticsPlayed's subscribers are connected."""
    cls.inbox = Inbox()
    cls.cv = cls.inbox.cv
    cls.commands, cls.played, cls.logs = [], [], []
    on_cmd = cls.inbox.callback(lambda msg, drone: cls.commands.append((drone, msg)))
    cls.subs = [rospy.Subscriber(contract.drone_vibration_topic(int(d[2:])), VibrationCommand, on_cmd,
                                 callback_args=d, queue_size=100) for d in drones]
    cls.subs.append(rospy.Subscriber(contract.HAPTICS_PLAYED, HapticsPlayed, cls.inbox.callback(cls.played.append),
                                     queue_size=50))
    cls.subs.append(rospy.Subscriber("/rosout", Log, cls.inbox.callback(cls.logs.append), queue_size=100))
    cls.pub = rospy.Publisher(contract.CONTACT, Contact, queue_size=10)
    if not wait_for_connections([cls.pub] + cls.subs[:len(drones) + 1], 30):
        raise AssertionError("the haptics node's topics never connected to the test within 30 s")
    rospy.sleep(0.3)
