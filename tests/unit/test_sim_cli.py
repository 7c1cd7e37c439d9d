"""`python -m dandelion.sim.crazyflie`: one URI line per drone, answers on its ports, clean exit on Ctrl-C."""
import os
import signal
import socket
import subprocess
import sys

from dandelion.testing.processes import free_port_block


def test_cli_serves_drones_and_exits_cleanly_on_sigint():
    base = free_port_block(3)
    proc = subprocess.Popen([sys.executable, "-m", "dandelion.sim.crazyflie", "--count", "3", "--base-port",
                             str(base), "--status-period", "0.2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    try:
        lines = [proc.stdout.readline().split() for _ in range(3)]
        assert lines == [[f"cf{i + 1}", f"udp://127.0.0.1:{base + i}"] for i in range(3)]
        for i in range(3):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
                c.settimeout(5)
                c.connect(("127.0.0.1", base + i))
                c.send(b"\xff")                       # cflib's scan probe
                assert c.recv(16)
        status = proc.stdout.readline()
        assert status.startswith("t=") and "cf3:" in status
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert "stopped after" in out and "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_refuses_bad_arguments():
    r = subprocess.run([sys.executable, "-m", "dandelion.sim.crazyflie", "--count", "2", "--positions", "0,0,0"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "1 positions given for 2 drones" in r.stderr
