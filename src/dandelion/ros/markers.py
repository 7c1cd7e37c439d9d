"""RViz markers for the swarm (/dandelion/markers, visualization_msgs/MarkerArray), frame ``world``:
drones (spheres, coloured by swarm state), their setpoints (small spheres), the hand (sphere), the links of
the follow topology (lines from the hand / parent drone to each drone) and the geofence (a wire box)."""
import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

STATE_COLOURS = {
    "IDLE": (0.6, 0.6, 0.6), "TAKEOFF": (0.2, 0.6, 1.0), "APPROACH": (1.0, 0.8, 0.0), "FOLLOW": (0.1, 0.9, 0.2),
    "LAND": (0.2, 0.6, 1.0), "HOLD": (1.0, 0.5, 0.0), "EMERGENCY": (1.0, 0.0, 0.0),
}


def _marker(mid, ns, kind, scale, rgb, alpha=1.0):
    m = Marker()
    m.header.frame_id = "world"
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = scale
    m.color = ColorRGBA(rgb[0], rgb[1], rgb[2], alpha)
    return m


def _pt(p):
    p = np.nan_to_num(np.asarray(p, float), nan=0.0)
    return Point(float(p[0]), float(p[1]), float(p[2]))


def topology_edges(follow):
    """(parent, child) index pairs of the follow controller's graph (-1 = the hand); the hand to every drone
    for controllers without a graph (rigid, apf)."""
    topo = getattr(follow, "topology", None)
    if topo is not None:
        return list(zip(topo.parent.tolist(), topo.child.tolist()))
    return [(-1, i) for i in range(follow.n)]


def _links(out, sup):
    """(hand position, parent, child) of every follow link in swarm indices (parent -1: the hand)."""
    sessions = getattr(sup, "sessions", None)
    if sessions is None:
        return [(out.hand_pos, a, b) for a, b in topology_edges(sup.follow)]
    res = []
    for name, s in sessions.items():
        idx = sup.index[name]
        hp = sup.hand_pos.get(name)
        hp = hp if hp is not None else np.full(3, np.nan)
        res += [(hp, -1 if a < 0 else int(idx[a]), int(idx[b])) for a, b in topology_edges(s.follow)]
    return res


def swarm_markers(out, sup, params, names) -> MarkerArray:
    import rospy
    stamp = rospy.Time.now()
    arr = MarkerArray()
    dd = params.markers["drone_diameter_m"]
    sessions = getattr(sup, "sessions", None)
    for i, name in enumerate(names):
        state = out.state if sessions is None else sessions[sup.session_of(i)[0]].machine.state
        rgb = STATE_COLOURS.get(state.value, (1, 1, 1))
        m = _marker(i, "drones", Marker.SPHERE, dd, rgb)
        m.pose.position = _pt(out.drone_pos[i])
        arr.markers.append(m)
        t = _marker(i, "labels", Marker.TEXT_VIEW_FACING, 0.06, (1, 1, 1))
        t.pose.position = _pt(out.drone_pos[i] + [0, 0, 0.08])
        t.text = name
        arr.markers.append(t)
        s = _marker(i, "setpoints", Marker.SPHERE, dd * 0.4, rgb, 0.5)
        if out.setpoints is not None and out.commanded[i]:
            s.pose.position = _pt(out.setpoints.position[i])
        else:
            s.action = Marker.DELETE
        arr.markers.append(s)
    hands = getattr(out, "hands", None)
    if hands is None:        # a plain Supervisor's result: one hand
        h = _marker(0, "hand", Marker.SPHERE, params.markers["hand_diameter_m"], (1.0, 0.4, 0.7),
                    1.0 if out.hand_valid else 0.3)
        h.pose.position = _pt(out.hand_pos)
        arr.markers.append(h)
    else:                    # every hand (dandelion.core.hands_supervisor), its last known pose
        for k, (name, r) in enumerate(hands):
            pos = sup.hand_pos.get(name)
            h = _marker(k, "hand", Marker.SPHERE, params.markers["hand_diameter_m"], (1.0, 0.4, 0.7),
                        1.0 if r is not None and r.hand_valid else 0.3)
            if pos is None:
                h.action = Marker.DELETE
            else:
                h.pose.position = _pt(pos)
            arr.markers.append(h)
    links = _marker(0, "links", Marker.LINE_LIST, 0.005, (0.8, 0.8, 1.0), 0.8)
    for hand_pos, a, b in _links(out, sup):
        links.points.append(_pt(hand_pos if a < 0 else out.drone_pos[a]))
        links.points.append(_pt(out.drone_pos[b]))
    arr.markers.append(links)
    sf = params.control.safety
    lo, hi = np.asarray(sf.geofence_min_m, float), np.asarray(sf.geofence_max_m, float)
    box = _marker(0, "geofence", Marker.LINE_LIST, 0.01, (1.0, 0.2, 0.2), 0.6)
    corners = [np.array([x, y, z]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    for i, a in enumerate(corners):
        for j, b in enumerate(corners):
            if i < j and np.sum(a != b) == 1:
                box.points += [_pt(a), _pt(b)]
    arr.markers.append(box)
    for m in arr.markers:
        m.header.stamp = stamp
    return arr
