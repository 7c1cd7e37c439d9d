"""The process that holds the libmotioncapture connection: ``python -m dandelion.mocap.worker '<json>'``.

The JSON argument is {"type": ..., "options": {...}, "parent_pid": ...}. The worker connects, then writes
every frame to its stdout as one message; nothing else is written there (file descriptor 1 is pointed at
stderr, so whatever the vendor SDKs print goes to the log, not into the stream). It ends when the
connection fails, when the node closes the pipe, and when the node dies (PR_SET_PDEATHSIG).

Why a process of its own: motioncapture.connect() holds the GIL while it blocks, and the Vicon and
OptiTrack backends block for good when no server answers, which would freeze every thread of a node;
a process can be given a deadline and killed, and a crash in the C++ SDK ends the worker, not the node.

Messages (see source.encode/decode): ("connected",), ("frame", t_s, [(name, x, y, z, qx, qy, qz, qw), ...])
with t_s the host time (time.time()) right after waitForNextFrame() returned, and ("error", kind, text)
with kind "type" (the library does not know the type), "connect" or "frame".
"""
import ctypes
import json
import os
import signal
import sys
import time

from dandelion.mocap.source import encode

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:   # the parent went before prctl took effect
        os._exit(0)


def stream_fd() -> int:
    """A private copy of stdout for the messages; fd 1 becomes stderr for the SDKs' own printing."""
    out = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return out


def write(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def connect(kind: str, options: dict, fd: int):
    """motioncapture.connect(kind, options), announced on fd: the connection, or None after an error message."""
    import numpy  # noqa: F401  (the binding imports it at the first position read: not mid-stream)
    import motioncapture   # only here: nothing else in dandelion needs the library
    try:
        mc = motioncapture.connect(kind, options)
    except RuntimeError as exc:
        text = str(exc)
        write(fd, encode(("error", "type" if "Unknown motion capture type" in text else "connect", text)))
        return None
    write(fd, encode(("connected",)))
    return mc


def run(kind: str, options: dict, fd: int) -> int:
    mc = connect(kind, options, fd)
    if mc is None:
        return 1
    while True:
        try:
            mc.waitForNextFrame()
            message = frame_message(time.time(), mc.rigidBodies)
        except RuntimeError as exc:
            write(fd, encode(("error", "frame", str(exc))))
            return 1
        write(fd, encode(message))


def frame_message(t_s: float, rigid_bodies: dict):
    """The ("frame", t_s, bodies) message of a libmotioncapture rigidBodies dict."""
    bodies = []
    for name, rb in rigid_bodies.items():
        p, q = rb.position, rb.rotation
        bodies.append((str(name), float(p[0]), float(p[1]), float(p[2]),
                       float(q.x), float(q.y), float(q.z), float(q.w)))
    return ("frame", t_s, bodies)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    spec = json.loads(argv[0])
    die_with_parent(int(spec["parent_pid"]))
    fd = stream_fd()
    try:
        return run(spec["type"], {str(k): str(v) for k, v in spec["options"].items()}, fd)
    except (BrokenPipeError, KeyboardInterrupt):
        return 0


if __name__ == "__main__":
    sys.exit(main())
