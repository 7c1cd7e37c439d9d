"""One fault-bench session's rosbag -> dandelion.faults.bag_checks.SessionRecord (rosbag only here).

Every time is the publisher's header stamp (ROS time), never rosbag's receipt time, which a loaded host delays.
True drone positions are the poses the software Crazyflies' node published on the drones' vicon topics; the
bench's own corrupt poses on those topics (another caller id) are left out. The true hand is
contract.SIM_HAND_TRUTH.
"""
import numpy as np

from dandelion.faults.bag_checks import SessionRecord
from dandelion.ros import contract


def bag_topics(names):
    """The topics the checks need, for the bag to record."""
    out = [contract.STATE, contract.SIM_HAND_TRUTH, contract.vicon_topic(contract.HAND_SUBJECT)]
    for nm in names:
        out += [contract.vicon_topic(nm), contract.drone_cmd_topic(int(nm[2:])), contract.drone_health_topic(nm)]
    return out


def read_session(path, names, t0, t_land, t1, sim_callers=(), hand_swaps=(), drone_masked=(), services=()):
    """The record of the session [t0, t1] (ROS time s) in the bag at ``path``. sim_callers: the caller ids of
    the software Crazyflies' nodes (default: every caller id whose name starts with /sim_crazyflies).
    services: the bench's calls (bag_checks.ServiceCall), which the bag does not hold."""
    import rosbag
    by_topic = {contract.vicon_topic(nm): nm for nm in names}
    cmd = {contract.drone_cmd_topic(int(nm[2:])): nm for nm in names}
    health_topic = {contract.drone_health_topic(nm): nm for nm in names}
    truth = {nm: ([], []) for nm in names}
    sp = {nm: ([], []) for nm in names}
    health = {nm: ([], [], [], []) for nm in names}
    flying = {nm: [] for nm in names}
    hand_t, hand_p, st_t, st_n, st_topo = [], [], [], [], []
    sim = tuple(sim_callers) or ("/" + contract.SIM_NODE,)
    with rosbag.Bag(path) as bag:
        for topic, msg, t, hdr in bag.read_messages(topics=bag_topics(names), return_connection_header=True):
            stamp = msg.header.stamp.to_sec() or t.to_sec()
            if not (t0 - 1.0 <= stamp <= t1 + 1.0):
                continue
            if topic in by_topic:
                caller = hdr.get("callerid", "")
                caller = caller.decode() if isinstance(caller, bytes) else caller
                if not caller.startswith(sim):
                    continue
                q = msg.transform.translation
                truth[by_topic[topic]][0].append(stamp)
                truth[by_topic[topic]][1].append((q.x, q.y, q.z))
            elif topic in cmd:
                r = sp[cmd[topic]]
                r[0].append(stamp)
                r[1].append((msg.position.x, msg.position.y, msg.position.z, msg.velocity.x, msg.velocity.y,
                             msg.velocity.z, msg.acceleration.x, msg.acceleration.y, msg.acceleration.z, msg.yaw_deg))
            elif topic in health_topic:
                h = health[health_topic[topic]]
                h[0].append(stamp)
                h[1].append(bool(msg.link_up))
                h[2].append(msg.flight_mode)
                h[3].append(msg.setpoint_age_s)
                flying[health_topic[topic]].append(bool(msg.flying))
            elif topic == contract.STATE:
                st_t.append(stamp)
                st_n.append(msg.state)
                st_topo.append(msg.topology)
            elif topic == contract.SIM_HAND_TRUTH:
                hand_t.append(stamp)
                hand_p.append((msg.point.x, msg.point.y, msg.point.z))

    def arr(t, p, width):
        t = np.array(t, float)
        p = np.array(p, float).reshape(-1, width)
        order = np.argsort(t, kind="stable")
        return t[order], p[order]

    order = np.argsort(np.array(st_t, float), kind="stable")
    health_out, motors = {}, {}
    for nm, (t, up, mode, age) in health.items():
        o = np.argsort(np.array(t, float), kind="stable")
        health_out[nm] = (np.array(t, float)[o], np.array(up, bool)[o], [mode[k] for k in o],
                          np.array(age, float)[o])
        motors[nm] = (np.array(t, float)[o], np.array(flying[nm], bool)[o])
    return SessionRecord(
        names=list(names), truth={nm: arr(*truth[nm], 3) for nm in names}, hand=arr(hand_t, hand_p, 3),
        setpoints={nm: arr(*sp[nm], 10) for nm in names},
        states=(np.array(st_t, float)[order], [st_n[k] for k in order]), health=health_out,
        t0=t0, t_land=t_land, t1=t1, hand_swaps=list(hand_swaps), drone_masked=list(drone_masked),
        motors=motors, topology=(np.array(st_t, float)[order], [st_topo[k] for k in order]),
        services=list(services))
