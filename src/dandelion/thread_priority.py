"""Raising the priority of one real-time thread (the haptics scheduler, the software Crazyflies' physics).

Linux only in effect: with pid 0, sched_setscheduler and setpriority change the calling thread alone, not its
process. SCHED_FIFO needs CAP_SYS_NICE (root, or `ulimit -r`); a negative nice needs it too, or a raised
RLIMIT_NICE. Where neither is allowed the thread keeps its priority and the answer says why.
"""
import os

FIFO_PRIORITY = 10
NICE = -10


def elevate_this_thread() -> str:
    """Give the calling thread SCHED_FIFO 10, else nice -10; returns what it got: "SCHED_FIFO 10",
    "nice -10" or "normal (<why>)"."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        return f"SCHED_FIFO {FIFO_PRIORITY}"
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, NICE)
        return f"nice {NICE}"
    except (AttributeError, PermissionError, OSError) as exc:
        return f"normal ({exc})"
