"""dandelion.thread_priority and the software Crazyflies' elevated physics thread: the priority is raised for
the calling thread only, and what the answer says is what the kernel reports for that thread."""
import os
import threading

from dandelion.sim.server import SimServer
from dandelion.thread_priority import elevate_this_thread


def policy_of(native_id):
    return os.sched_getscheduler(native_id), os.getpriority(os.PRIO_PROCESS, native_id)


def reported(got, native_id):
    """The (policy, nice) the answer promises, checked against the kernel's view of that thread."""
    policy, nice = policy_of(native_id)
    if got.startswith("SCHED_FIFO"):
        return policy == os.SCHED_FIFO and os.sched_getparam(native_id).sched_priority == int(got.split()[1])
    if got.startswith("nice"):
        return policy == os.SCHED_OTHER and nice == int(got.split()[1])
    return got.startswith("normal (") and policy == os.SCHED_OTHER


def test_only_the_calling_thread_is_raised():
    before = policy_of(threading.get_native_id())
    out = {}

    def worker():
        out["got"] = elevate_this_thread()
        out["ok"] = reported(out["got"], threading.get_native_id())
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert out["ok"], out["got"]
    assert policy_of(threading.get_native_id()) == before, "the caller's own thread changed"


def test_the_sim_raises_its_physics_thread_only_when_asked():
    for elevate in (False, True):
        srv = SimServer(1, base_port=0, elevate=elevate).start()
        try:
            tid = srv._physics_thread.native_id
            if elevate:
                assert srv.priority != "normal" and reported(srv.priority, tid), srv.priority
            else:
                assert srv.priority == "normal" and policy_of(tid)[0] == os.SCHED_OTHER
        finally:
            srv.stop()
