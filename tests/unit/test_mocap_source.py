"""LibmotioncaptureSource against the real library: the mock backend through the worker process, a worker
that dies, systems that refuse or never answer, close from another thread, a worker outliving its node."""
import os
import signal
import subprocess
import sys
import threading
import time

import psutil
import pytest

from dandelion.mocap.config import MocapConfig
from dandelion.mocap.frame import validate
from dandelion.mocap.source import ConnectionLost, LibmotioncaptureSource, MocapError
from dandelion.testing.processes import free_port

BODIES = "hand(0,0,1,1,0,0,0) cf1(0.1,0.3,1.3,0.7071068,0.7071068,0,0) ghost(nan,0,0,1,0,0,0)"


def mock_source():
    cfg = MocapConfig.from_params({"type": "mock", "options": {"rigid_bodies": BODIES}})
    return LibmotioncaptureSource(cfg.type, cfg.connect_options, cfg.description)


def next_frame(src, timeout_s=10.0):
    f = src.next_frame(timeout_s)
    assert f is not None, "no frame from the mock within 10 s"
    return f


@pytest.fixture
def mock():
    src = mock_source()
    src.open(30.0)
    yield src
    src.close()


def test_mock_frames_carry_the_configured_poses(mock):
    frames = [next_frame(mock) for _ in range(5)]
    by_name = {b.name: b for b in frames[-1].bodies}
    assert set(by_name) == {"hand", "cf1", "ghost"}
    assert by_name["cf1"].position == pytest.approx((0.1, 0.3, 1.3), abs=1e-6)        # float32 in the library
    assert by_name["cf1"].quaternion == pytest.approx((0.7071068, 0.0, 0.0, 0.7071068), abs=1e-6)  # (x, y, z, w)
    assert by_name["hand"].quaternion == (0.0, 0.0, 0.0, 1.0)
    poses, rejected = validate(frames[-1])
    assert sorted(b.name for b in poses) == ["cf1", "hand"]
    assert rejected == [("ghost", "non-finite value in pose")]
    stamps = [f.t_s for f in frames]
    assert stamps == sorted(stamps) and len(set(stamps)) == 5
    assert abs(stamps[-1] - time.time()) < 60.0      # host wall-clock time, not a system clock


def test_a_dead_worker_is_a_lost_connection_and_open_connects_again(mock):
    next_frame(mock)
    pid = mock.worker_pid
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(ConnectionLost, match=r"worker process ended \(exit code -9\)"):
        for _ in range(1000):
            mock.next_frame(1.0)
    mock.close()
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    mock.open(30.0)
    assert mock.worker_pid != pid and next_frame(mock).bodies


def test_unknown_type_is_fatal_and_a_refused_connection_is_not():
    with pytest.raises(MocapError) as e:
        LibmotioncaptureSource("phasespace", {}).open(30.0)
    assert e.value.fatal and "Unknown motion capture type" in str(e.value)
    port = free_port()      # nothing listens there: QTM's connect fails at once
    src = LibmotioncaptureSource("qualisys", {"hostname": "127.0.0.1", "port": str(port)}, "qualisys at 127.0.0.1")
    with pytest.raises(MocapError) as e:
        src.open(30.0)
    assert not e.value.fatal and "Error connecting QTM" in str(e.value) and src.worker_pid is None


def test_a_system_that_never_answers_is_given_up_at_the_deadline():
    # The Vicon SDK's connect blocks (holding the GIL) while no DataStream server answers.
    src = LibmotioncaptureSource("vicon", {"hostname": "127.0.0.1"}, "vicon at 127.0.0.1")
    with pytest.raises(MocapError, match=r"^no connection within 1 s$") as e:
        src.open(1.0)
    assert not e.value.fatal and src.worker_pid is None


def test_close_from_another_thread_ends_a_waiting_next_frame(mock):
    next_frame(mock)
    result = []

    def reader():
        try:
            while True:
                mock.next_frame(0.5)
        except ConnectionLost as exc:
            result.append(str(exc))

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    time.sleep(0.2)
    mock.close()
    t.join(30.0)
    assert not t.is_alive() and result


def test_the_worker_dies_with_its_node(tmp_path):
    code = ("import sys, os, time\n"
            "from dandelion.mocap.source import LibmotioncaptureSource\n"
            "s = LibmotioncaptureSource('mock', {'rigid_bodies': 'a(0,0,1,1,0,0,0)'})\n"
            "s.open(30.0)\nprint(s.worker_pid, flush=True)\nos._exit(0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    pid = int(out.stdout.strip())
    deadline = time.monotonic() + 20.0
    while psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline, f"worker {pid} outlived its parent"
        time.sleep(0.05)


def test_frames_that_queued_up_give_way_to_the_newest(mock):
    next_frame(mock)
    time.sleep(0.3)                   # the mock keeps sending at 100 Hz: ~30 frames wait in the pipe
    f = next_frame(mock)
    assert mock.stale_skipped >= 10
    assert time.time() - f.t_s < 0.1 + 0.3   # the newest of them (an old one would be ~0.3 s old)
    g = next_frame(mock)
    assert g.t_s > f.t_s


def test_a_worker_that_cannot_start_or_speaks_garbage_is_an_error_not_a_crash(tmp_path):
    with pytest.raises(MocapError, match="cannot start the worker"):
        LibmotioncaptureSource("mock", {}, worker=(str(tmp_path / "missing"),)).open(5.0)
    garbage = tmp_path / "garbage.py"
    garbage.write_text("import os, struct, time\nos.write(1, struct.pack('<I', 5) + b'abcde')\ntime.sleep(30)\n")
    with pytest.raises(MocapError, match="unreadable message"):
        LibmotioncaptureSource("mock", {}, worker=(sys.executable, str(garbage))).open(10.0)
