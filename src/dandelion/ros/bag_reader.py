"""A session's rosbag -> the messages dandelion.experiment.bag2tables summarizes (rosbag only here).

read_bag(path) returns (states [(t_s, msg)], contacts [(t_s, msg)], played [(t_s, msg)], health {name: last
msg}) from the contract's topics: the swarm state (stamped by its header, else by the bag's time), the
Unity contacts, the haptic patterns played and every drone's health.
"""
from dandelion.ros import contract


def read_bag(path):
    import rosbag
    states, contacts, played, health = [], [], [], {}
    with rosbag.Bag(path) as bag:
        for topic, msg, t in bag.read_messages():
            ts = t.to_sec()
            if topic == contract.STATE:
                states.append((msg.header.stamp.to_sec() or ts, msg))
            elif topic == contract.CONTACT:
                contacts.append((ts, msg))
            elif topic == contract.HAPTICS_PLAYED:
                played.append((ts, msg))
            elif topic == contract.drone_health_topic(getattr(msg, "name", "") or "?"):
                health[msg.name] = msg   # a DroneHealth on its drone's own topic
    states.sort(key=lambda x: x[0])
    return states, contacts, played, health


def header_stamps(path, topics, with_receipt=False):
    """{topic: [header stamp s, ...]} for each of ``topics`` (stamped messages; the bag's receipt time where a
    stamp is zero); with_receipt: [(stamp s, receipt s), ...]. The bag's receipt times say when rosbag got
    around to it, which a loaded host delays for every topic at once; the stamps say when the publisher
    stamped each message."""
    import rosbag
    out = {t: [] for t in topics}
    with rosbag.Bag(path) as bag:
        for topic, msg, t in bag.read_messages(topics=list(topics)):
            stamp = msg.header.stamp.to_sec() or t.to_sec()
            out[topic].append((stamp, t.to_sec()) if with_receipt else stamp)
    return out


def stamped_positions(path, topic):
    """(stamps (T,) s, positions (T, 3) m) of a PoseStamped topic, in the order recorded: what its publisher
    sent and when it stamped it."""
    import numpy as np
    import rosbag
    t, p = [], []
    with rosbag.Bag(path) as bag:
        for _, msg, _ in bag.read_messages(topics=[topic]):
            q = msg.pose.position
            t.append(msg.header.stamp.to_sec())
            p.append((q.x, q.y, q.z))
    return np.array(t, float), np.array(p, float).reshape(-1, 3)
