"""Local helper processes for tests and benchmarks: free ports, starting a process and waiting until it says it
is ready, and stopping a process group for good."""
import os
import random
import signal
import socket
import subprocess
import threading
import time
from collections import deque
from typing import Optional, Sequence


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS picks it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_port_block(count: int, host: str = "127.0.0.1", start: int = 20000, stop: int = 60000) -> int:
    """A base port with ``count`` consecutive free UDP ports (for tests that want consecutive ports)."""
    rnd = random.Random(os.getpid() ^ int(time.time() * 1000))
    for _ in range(200):
        base = rnd.randrange(start, stop - count)
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError(f"no block of {count} free UDP ports found")


def stop_process_group(proc: subprocess.Popen, timeout_s: float = 15.0) -> None:
    """SIGINT the process group of ``proc`` (started with start_new_session=True); SIGKILL it if it is still
    running after ``timeout_s``. A group that is already gone is not an error."""
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=timeout_s)
    except ProcessLookupError:
        proc.wait()
    except Exception:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


def exit_on_sigterm(code: int = 143) -> None:
    """Turn SIGTERM (e.g. from `timeout`) into SystemExit, so every ``finally:`` and context manager of a
    bench or tool still stops the roscore, nodes and sims it started."""
    import signal
    import sys
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(code))


def _die_with_parent() -> None:
    # If the parent is killed without teardown, the kernel stops the child too: nothing is left running.
    import ctypes
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class ReadyProcess:
    """A child process in its own process group, started and read until a line of its stdout contains
    ``ready_text`` (no waiting when it is None). ``lines`` holds the stdout lines up to and including the ready
    line; after it, a reader thread keeps the pipe drained (a child that goes on printing never blocks on a
    full pipe) and keeps the last lines for :meth:`output`. Its stderr goes to a log file, so :meth:`output`
    can show what it said when a test fails; :meth:`stop` stops the whole group."""

    def __init__(self, args: Sequence[str], name: str, ready_text: Optional[str], env: Optional[dict] = None,
                 timeout_s: float = 30.0, cwd: Optional[str] = None):
        self.name = name
        self.log_path = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"{name}-{os.getpid()}-{time.time_ns()}.log")
        self.log = open(self.log_path, "w+")
        self.proc = subprocess.Popen(list(args), cwd=cwd, env=env or os.environ.copy(), stdout=subprocess.PIPE,
                                     stderr=self.log, text=True, start_new_session=True, preexec_fn=_die_with_parent)
        self.lines = []
        deadline = time.monotonic() + timeout_s
        while ready_text is not None:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"{name} exited before it was ready:\n{self.output()}")
            self.lines.append(line)
            if ready_text in line:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"{name} not ready after {timeout_s} s:\n{self.output()}")
        self._later = deque(maxlen=200)
        self._reader = threading.Thread(target=self._drain, name=f"{name}-stdout", daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        try:
            for line in self.proc.stdout:
                self._later.append(line)
        except (ValueError, OSError):  # the pipe was closed by stop()
            pass

    def output(self) -> str:
        """What the process printed: its stdout lines (up to ready, then the last ones) and the end of its stderr
        log."""
        self.log.flush()
        with open(self.log_path) as f:
            return "".join(self.lines) + "".join(getattr(self, "_later", ())) + f.read()[-8000:]

    def stop(self) -> None:
        if self.proc.poll() is None:
            stop_process_group(self.proc, timeout_s=10)
        if hasattr(self, "_reader"):
            self._reader.join(timeout=5)  # the child is gone: the reader sees end of file
        self.proc.stdout.close()
        self.log.close()
