"""Waiting on the ROS graph: for publishers/subscribers to connect, for a parameter a node sets once it is
ready, and for messages that callbacks collect (one condition variable, notified by every message).

Used by the study presenter and the rostest scripts under tests/ros/. Timeouts are wall-clock seconds.
"""
import threading
import time

import rospy


def is_connected(endpoint) -> bool:
    """True when a rospy Publisher has a subscriber linked, or a Subscriber has finished the handshake with a
    publisher. A Subscriber's get_num_connections() is not enough: rospy counts a link before its connecting
    thread has even opened the socket, and a message published in that window never reaches it. The handshake
    is done once the transport knows its remote end (rospy sets it after reading the publisher's header)."""
    if isinstance(endpoint, rospy.Subscriber):
        return any(getattr(c, "remote_endpoint", (None,))[0] is not None and not getattr(c, "done", False)
                   for c in list(endpoint.impl.connections))
    return endpoint.get_num_connections() > 0


def wait_for_connections(endpoints, timeout_s: float, poll_s: float = 0.05) -> bool:
    """Wait until every rospy Publisher/Subscriber in ``endpoints`` is connected (is_connected).
    True when they all are; False after timeout_s or on shutdown."""
    deadline = time.monotonic() + timeout_s
    while not all(is_connected(e) for e in endpoints):
        if time.monotonic() > deadline or rospy.is_shutdown():
            return False
        time.sleep(poll_s)
    return True


def publisher_reaches_all(node: str, topic: str) -> bool:
    """True when ``node`` (another process, e.g. the bridge) publishes ``topic`` and is connected to every
    subscriber of it that the master knows (from the node's own getBusInfo). A message it publishes now
    reaches them all; before that, rospy hands it only to the subscribers already connected."""
    from xmlrpc.client import ServerProxy
    import rosgraph
    master = rosgraph.Master(rospy.get_name())
    try:
        _, subs, _ = master.getSystemState()
        code, _, info = ServerProxy(master.lookupNode(node)).getBusInfo(rospy.get_name())
    except (rosgraph.MasterError, OSError):
        return False
    want = set(next((nodes for t, nodes in subs if t == topic), ()))
    have = {c[1] for c in info if c[2] == "o" and c[4] == topic} if code == 1 else set()
    return bool(want) and want <= have


def wait_for_publisher_links(node: str, topics, timeout_s: float, poll_s: float = 0.1) -> bool:
    """Wait until ``node`` reaches every subscriber of each of ``topics`` (publisher_reaches_all);
    False after timeout_s or on shutdown."""
    deadline = time.monotonic() + timeout_s
    while not all(publisher_reaches_all(node, t) for t in topics):
        if time.monotonic() > deadline or rospy.is_shutdown():
            return False
        time.sleep(poll_s)
    return True


def node_pid(node: str) -> int:
    """The process id of a running ROS node, as the node itself reports it (its getPid XML-RPC call)."""
    from xmlrpc.client import ServerProxy
    import rosgraph
    code, msg, pid = ServerProxy(rosgraph.Master(rospy.get_name()).lookupNode(node)).getPid(rospy.get_name())
    if code != 1:
        raise RuntimeError(f"{node}: getPid failed: {msg}")
    return int(pid)


def wait_for_param(name: str, timeout_s: float, poll_s: float = 0.1):
    """The value of parameter ``name`` once it exists (a node sets it when it is ready to be used);
    KeyError naming it if it is still unset after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while not rospy.has_param(name) and time.monotonic() < deadline and not rospy.is_shutdown():
        time.sleep(poll_s)
    return rospy.get_param(name)


class Inbox:
    """What subscriber callbacks received, guarded by one condition variable (``cv``) that every message
    notifies, so a reader can wait for a predicate over the collected messages."""

    def __init__(self):
        self.cv = threading.Condition()

    def callback(self, store):
        """A rospy callback that runs ``store(msg, *callback_args)`` holding ``cv``, then wakes the waiters."""
        def on_message(msg, *args):
            with self.cv:
                store(msg, *args)
                self.cv.notify_all()
        return on_message

    def wait(self, pred, timeout_s: float, poll_s: float = 0.1) -> bool:
        """Wait (holding ``cv``) until pred() is true; False if it is still false after timeout_s. pred is
        re-checked on every message and at least every poll_s, so it may also look at things no message
        announces (e.g. a publisher's connection count)."""
        deadline = time.monotonic() + timeout_s
        with self.cv:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cv.wait(min(left, poll_s))
            return True
