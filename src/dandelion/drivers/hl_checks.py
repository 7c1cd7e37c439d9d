"""Checks of high-level commander requests before they go to a drone (pure; docs/driver.md "Scripted flights").

The firmware answers nothing a host can act on for most bad requests: a NaN duration, a trajectory id past
its 31 definitions, pieces past the end of the trajectory memory or a start of a trajectory never defined
are taken silently or ignored (docs/crtp.md "Commands"). Each ``*_problem`` function returns "" when the
request is fine, else one sentence naming the field and the bad value, which the driver returns in its
CommandResult and the crazyflie node in its service response.
"""
import math
from dataclasses import dataclass
from typing import Iterable, Sequence, Tuple

POLY4D_COEFFS = 8                         # power-basis coefficients per axis (t^0 .. t^7)
POLY4D_PIECE_BYTES = 4 * POLY4D_COEFFS * 4 + 4   # float p[4][8] + float duration, as the memory stores it
NUM_TRAJECTORY_IDS = 31                   # trajectory definitions the firmware holds (ids 0..30)
FLOAT32_MAX = 3.4028234663852886e38
GROUP_MASK_MAX = 0xFF


@dataclass(frozen=True)
class TrajectoryPiece:
    """One poly4d piece: duration and 8 coefficients per axis (x, y, z in m, yaw in rad; t in s from the
    piece's start)."""
    duration_s: float
    x: Tuple[float, ...]
    y: Tuple[float, ...]
    z: Tuple[float, ...]
    yaw: Tuple[float, ...]


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)


def group_mask_problem(mask) -> str:
    if isinstance(mask, bool) or not isinstance(mask, int) or not 0 <= mask <= GROUP_MASK_MAX:
        return f"groupMask {mask!r}: must be an integer 0..{GROUP_MASK_MAX}"
    return ""


def duration_problem(duration_s, what="duration") -> str:
    if not _finite(duration_s) or duration_s <= 0:
        return f"{what} {duration_s!r} s: must be finite and > 0"
    return ""


def takeoff_problem(height_m, duration_s, yaw_deg=None) -> str:
    if not _finite(height_m) or height_m <= 0:
        return f"height {height_m!r} m: must be finite and > 0"
    if yaw_deg is not None and not _finite(yaw_deg):
        return f"yaw {yaw_deg!r}: must be finite"
    return duration_problem(duration_s)


def land_problem(height_m, duration_s, yaw_deg=None) -> str:
    if not _finite(height_m) or height_m < 0:
        return f"height {height_m!r} m: must be finite and >= 0"
    if yaw_deg is not None and not _finite(yaw_deg):
        return f"yaw {yaw_deg!r}: must be finite"
    return duration_problem(duration_s)


def go_to_problem(position_m: Sequence[float], yaw_deg, duration_s) -> str:
    p = tuple(position_m)
    if len(p) != 3 or not _finite(*p):
        return f"goal {p!r}: must be 3 finite numbers (m)"
    if not _finite(yaw_deg):
        return f"yaw {yaw_deg!r}: must be finite"
    return duration_problem(duration_s)


def trajectory_id_problem(trajectory_id) -> str:
    if isinstance(trajectory_id, bool) or not isinstance(trajectory_id, int) \
            or not 0 <= trajectory_id < NUM_TRAJECTORY_IDS:
        return f"trajectoryId {trajectory_id!r}: must be 0..{NUM_TRAJECTORY_IDS - 1} (the firmware's definitions)"
    return ""


def piece_problem(k: int, piece: TrajectoryPiece) -> str:
    if not _finite(piece.duration_s) or not 0 < piece.duration_s <= FLOAT32_MAX:
        return f"pieces[{k}].duration {piece.duration_s!r} s: must be finite and > 0"
    for axis in ("x", "y", "z", "yaw"):
        c = tuple(getattr(piece, axis))
        if len(c) != POLY4D_COEFFS:
            return f"pieces[{k}].poly_{axis}: {len(c)} coefficients, must be {POLY4D_COEFFS}"
        if not _finite(*c) or max(abs(v) for v in c) > FLOAT32_MAX:
            return f"pieces[{k}].poly_{axis}: non-finite or beyond float32 coefficient in {c!r}"
    return ""


def upload_problem(trajectory_id, piece_offset, pieces: Sequence[TrajectoryPiece], memory_bytes: int) -> str:
    """What is wrong with writing pieces at piece index piece_offset of a trajectory memory of memory_bytes."""
    why = trajectory_id_problem(trajectory_id)
    if why:
        return why
    if isinstance(piece_offset, bool) or not isinstance(piece_offset, int) or piece_offset < 0:
        return f"pieceOffset {piece_offset!r}: must be an integer >= 0"
    if not pieces:
        return "pieces: empty (a trajectory needs at least one piece)"
    capacity = memory_bytes // POLY4D_PIECE_BYTES
    if piece_offset + len(pieces) > capacity:
        return (f"pieceOffset {piece_offset} + {len(pieces)} pieces: the trajectory memory ({memory_bytes} bytes) "
                f"holds {capacity} pieces of {POLY4D_PIECE_BYTES} bytes")
    for k, piece in enumerate(pieces):
        why = piece_problem(k, piece)
        if why:
            return why
    return ""


def start_problem(trajectory_id, timescale, uploaded: Iterable[int]) -> str:
    why = trajectory_id_problem(trajectory_id)
    if why:
        return why
    uploaded = sorted(uploaded)
    if trajectory_id not in uploaded:
        return (f"trajectoryId {trajectory_id}: unknown, not uploaded on this link (uploaded: "
                f"{', '.join(map(str, uploaded)) or 'none'})")
    if not _finite(timescale) or timescale <= 0:
        return f"timescale {timescale!r}: must be finite and > 0 (> 1 is slower)"
    return ""


def overlapping(a: Tuple[int, int], b: Tuple[int, int]) -> bool:
    """Whether piece ranges [start, end) a and b share a piece."""
    return a[0] < b[1] and b[0] < a[1]
