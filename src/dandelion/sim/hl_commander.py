"""CRTP port 8 (high-level commander) of the software Crazyflie, as crtp_commander_high_level.c answers
it: set group mask, takeoff/land (v1 and v2 with yaw), go_to (v1 and v2: relative, linear), stop,
define_trajectory (from the trajectory memory, poly4d or compressed), start_trajectory (v1 and v2: time
scale, relative position, relative yaw, reversed). Every command is answered ``[cmd, b1, b2, ret]``.

Return codes as the firmware: 0; ENOEXEC (8) for an unknown command, a trajectory id >= 31 in
define_trajectory, or a compressed trajectory started with a time scale != 1 or reversed; 1 while the drone
is locked (the firmware's isBlocked). Starting a trajectory id that was never defined is answered 0 and
does nothing (as the firmware). Where the firmware would read outside the trajectory memory or play a
definition of zero pieces, the sim refuses with ENOEXEC and a warning instead, and the drone keeps what it
was doing. A trajectory over memory never written is played (the firmware cannot
tell: zeros are zero-length pieces ending at the origin, or at the start when relative) with a warning.
"""
import math
import struct
from dataclasses import dataclass

import numpy as np

from . import protocol as P
from .planner import Goal
from .trajectory import POLY4D_SIZE, Piecewise, hold, read_compressed, read_poly4d

ENOEXEC = 8
NUM_TRAJECTORY_DEFINITIONS = 31
TRAJECTORY_LOCATION_INVALID, TRAJECTORY_LOCATION_MEM = 0, 1
TYPE_POLY4D, TYPE_POLY4D_COMPRESSED = 0, 1

CMD_SET_GROUP_MASK, CMD_TAKEOFF, CMD_LAND, CMD_STOP, CMD_GO_TO, CMD_START_TRAJECTORY, \
    CMD_DEFINE_TRAJECTORY, CMD_TAKEOFF_2, CMD_LAND_2 = range(9)
CMD_GO_TO_2, CMD_START_TRAJECTORY_2 = 12, 13


@dataclass
class TrajectoryDefinition:
    location: int = TRAJECTORY_LOCATION_INVALID     # never defined
    type: int = TYPE_POLY4D
    offset: int = 0
    n_pieces: int = 0


class HighLevelCommander:
    """Port 8 of one drone; plans go to fw.planner, trajectories are read from fw.memory.trajectory."""

    def __init__(self, fw):
        self.fw = fw
        self.group_mask = 0
        self.definitions = [TrajectoryDefinition() for _ in range(NUM_TRAJECTORY_DEFINITIONS)]

    def handle(self, ch, p, now):
        ret = self.command(p[0], p, now)
        head = bytes(p[:3]).ljust(3, b"\0")
        return [P.packet(P.PORT_SETPOINT_HL, ch, head + bytes([ret & 0xFF]))]

    def in_group(self, mask):
        return mask == 0 or (mask & self.group_mask) != 0

    def _start_goal(self, now):
        """The last setpoint, or the estimate at rest when the planner is idle (the firmware's pos/yaw)."""
        fw = self.fw
        s = fw.sensors()
        est = Goal(np.array(s.est_pos, float), np.zeros(3), np.zeros(3), math.radians(fw.yaw_deg))
        return est, fw.planner._start(now, est)

    def command(self, cmd, p, now) -> int:
        fw = self.fw
        if cmd == CMD_SET_GROUP_MASK:
            self.group_mask = p[1]
            return 0
        if cmd == CMD_DEFINE_TRAJECTORY:
            tid, location, ttype, offset, n_pieces = struct.unpack_from("<BBBIB", p, 1)
            if tid >= NUM_TRAJECTORY_DEFINITIONS:
                fw._warn(("tid", tid), "define_trajectory: id %d >= %d refused (ENOEXEC)", tid,
                         NUM_TRAJECTORY_DEFINITIONS)
                return ENOEXEC
            self.definitions[tid] = TrajectoryDefinition(location, ttype, offset, n_pieces)
            return 0
        if cmd not in (CMD_TAKEOFF, CMD_LAND, CMD_STOP, CMD_GO_TO, CMD_TAKEOFF_2, CMD_LAND_2, CMD_GO_TO_2,
                       CMD_START_TRAJECTORY, CMD_START_TRAJECTORY_2):
            fw._warn(("hl", cmd), "unsupported high-level command %d (spiral?): ENOEXEC", cmd)
            return ENOEXEC
        if cmd == CMD_STOP:
            if self.in_group(p[1]):
                fw.hl_stop()
            return 0
        if fw.locked:
            return 1
        if not self.in_group(p[1]):
            return 0
        est, start = self._start_goal(now)
        planner = fw.planner
        if cmd in (CMD_TAKEOFF_2, CMD_LAND_2):
            _, height, yaw, use_current, duration = struct.unpack_from("<Bff?f", p, 1)
            yaw = None if use_current else yaw
        elif cmd in (CMD_TAKEOFF, CMD_LAND):
            _, height, duration = struct.unpack_from("<Bff", p, 1)
            yaw = None
        if cmd in (CMD_TAKEOFF, CMD_TAKEOFF_2):
            planner.takeoff(now, est, height, yaw, duration)
        elif cmd in (CMD_LAND, CMD_LAND_2):
            planner.land(now, est, height, yaw, duration)
        elif cmd == CMD_GO_TO:
            _, rel, x, y, z, yaw, duration = struct.unpack_from("<BBfffff", p, 1)
            planner.go_to(now, est, (x, y, z), yaw, duration, relative=bool(rel))
        elif cmd == CMD_GO_TO_2:
            _, rel, lin, x, y, z, yaw, duration = struct.unpack_from("<BBBfffff", p, 1)
            planner.go_to(now, est, (x, y, z), yaw, duration, relative=bool(rel), linear=bool(lin))
        else:
            if cmd == CMD_START_TRAJECTORY:
                _, rel, rev, tid, scale = struct.unpack_from("<BBBBf", p, 1)
                rel_yaw = False
            else:
                _, rel, rel_yaw, rev, tid, scale = struct.unpack_from("<BBBBBf", p, 1)
            ret = self._start_trajectory(now, start, tid, bool(rel), bool(rel_yaw), bool(rev), scale)
            if ret is None:
                return 0
            if ret != 0:
                return ret
        fw.hl_started()
        return 0

    def _start_trajectory(self, now, start, tid, relative, relative_yaw, reversed_, timescale):
        """0 started, an error code, or None: answered 0 but nothing starts (as the firmware)."""
        fw = self.fw
        if tid >= NUM_TRAJECTORY_DEFINITIONS:
            fw._warn(("tstart", tid), "start_trajectory: id %d >= %d ignored (the firmware answers 0)", tid,
                     NUM_TRAJECTORY_DEFINITIONS)
            return None        # answered 0, nothing starts
        d = self.definitions[tid]
        mem = fw.memory.trajectory
        if d.location != TRAJECTORY_LOCATION_MEM or d.type not in (TYPE_POLY4D, TYPE_POLY4D_COMPRESSED):
            return None        # the firmware ignores other locations/types
        if d.type == TYPE_POLY4D_COMPRESSED and (timescale != 1 or reversed_):
            fw._warn(("cscale", tid), "start_trajectory %d: a compressed trajectory plays at time scale 1, "
                     "never reversed (ENOEXEC)", tid)
            return ENOEXEC
        if not (math.isfinite(timescale) and timescale > 0):
            fw._warn(("tscale", tid), "start_trajectory %d: time scale %r refused (ENOEXEC)", tid, timescale)
            return ENOEXEC
        try:
            if d.type == TYPE_POLY4D:
                traj = Piecewise(read_poly4d(mem.data, d.offset, d.n_pieces), timescale, reversed_)
                used = (d.offset, d.offset + d.n_pieces * POLY4D_SIZE)
            else:
                pos, yaw, pieces = read_compressed(mem.data, d.offset)
                traj = Piecewise(pieces) if pieces else hold(pos, yaw)
                used = (d.offset, d.offset + 8)
        except ValueError as exc:
            fw._warn(("tbad", tid), "start_trajectory %d refused (ENOEXEC): %s", tid, exc)
            return ENOEXEC
        if not mem.was_written(*used):
            fw._warn(("tunwritten", tid), "start_trajectory %d: bytes %d..%d of the trajectory memory were "
                     "never written; playing them as the firmware would", tid, used[0], used[1])
        if relative:
            traj.make_relative(start.pos, start.yaw if relative_yaw else None)
        fw.planner.start_trajectory(now, traj)
        return 0
