"""Local helper processes for tests and benchmarks: free ports, and stopping a process group for good."""
import os
import random
import signal
import socket
import subprocess
import time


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
