"""The memory subsystem of the software Crazyflie through the real cflib 0.1.34 over UDP: the memory TOC
of a bare Crazyflie 2.1, the EEPROM config block, trajectory memory upload and read-back, the memory
tester, and EIO for reads and writes past a memory's end (crtp_mem.c). No assertion on wall-clock speed."""
import threading


import cflib.crtp
from cflib.crazyflie.mem import MemoryElement
from cflib.crazyflie.mem.trajectory_memory import Poly4D

Poly = Poly4D.Poly
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from dandelion.sim import memory as M
from dandelion.sim.testing import wait_until

cflib.crtp.init_drivers()


class Waiter:
    """Collects one callback's arguments from cflib's memory threads."""

    def __init__(self):
        self.ev, self.args = threading.Event(), None

    def __call__(self, *args):
        self.args = args
        self.ev.set()

    def wait(self, timeout_s=10.0):
        assert self.ev.wait(timeout_s), "no callback"
        return self.args


def answer(cf, ok_caller, fail_caller, mem, addr, request, timeout_s=10.0):
    """Send a memory request and wait for cflib's OK or failed callback for (mem, addr):
    ("ok", args) or ("failed", None); asserts an answer came."""
    ok, bad = Waiter(), Waiter()

    def on_ok(m, a, *args):
        if m.id == mem.id and a == addr:
            ok(*args)

    def on_fail(m, a, *_):
        if m.id == mem.id and a == addr:
            bad()
    ok_caller.add_callback(on_ok)
    fail_caller.add_callback(on_fail)
    try:
        request()
        assert wait_until(lambda: ok.ev.is_set() or bad.ev.is_set(), timeout_s), "no memory answer"
        return ("ok", ok.args) if ok.ev.is_set() else ("failed", None)
    finally:
        ok_caller.remove_callback(on_ok)
        fail_caller.remove_callback(on_fail)


def read_mem(cf, mem, addr, n):
    """(True, data) or (False, None) of a raw read through cflib's memory handler."""
    got, args = answer(cf, cf.mem.mem_read_cb, cf.mem.mem_read_failed_cb, mem, addr,
                       lambda: cf.mem.read(mem, addr, n))
    return (True, bytes(args[0])) if got == "ok" else (False, None)


def write_mem(cf, mem, addr, data):
    """True on the firmware's OK, False on its EIO."""
    got, _ = answer(cf, cf.mem.mem_write_cb, cf.mem.mem_write_failed_cb, mem, addr,
                    lambda: cf.mem.write(mem, addr, data))
    return got == "ok"


def test_memory_toc_of_a_bare_cf21_and_the_config_block(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        cf = scf.cf
        done = Waiter()
        cf.mem.refresh(done)
        done.wait()
        types = [(m.id, m.type, m.size) for m in cf.mem.mems]
        assert types == [(0, MemoryElement.TYPE_I2C, M.EEPROM_SIZE), (1, MemoryElement.TYPE_TRAJ, 4096),
                         (2, MemoryElement.TYPE_MEMORY_TESTER, 4096),
                         (3, MemoryElement.TYPE_DECK_MEMORY, 0x10000000 * 5), (4, 0x20, 0x18000)]
        (eeprom,) = cf.mem.get_mems(MemoryElement.TYPE_I2C)
        got = Waiter()
        eeprom.update(got)
        got.wait()
        assert eeprom.valid
        assert eeprom.elements["radio_channel"] == 80 and eeprom.elements["radio_speed"] == 2
        assert eeprom.elements["radio_address"] == 0xE7E7E7E7E7
        # Write a new channel through cflib's own element, read it back from the drone's EEPROM.
        eeprom.elements["radio_channel"] = 42
        wrote = Waiter()
        eeprom.write_data(wrote)
        wrote.wait()
        assert s.firmware(1).memory.eeprom.data[5] == 42
        eeprom.elements = {}
        again = Waiter()
        eeprom.update(again)
        again.wait()
        assert eeprom.valid and eeprom.elements["radio_channel"] == 42


def test_trajectory_memory_upload_read_back_and_errors_past_the_end(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        cf = scf.cf
        (traj,) = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        traj.trajectory = [Poly4D(1.5, Poly([0.1 * i for i in range(8)]), Poly([1.0] * 8), Poly([0.5] * 8),
                                  Poly([0.0] * 8)) for _ in range(3)]
        assert traj.write_data_sync(), "upload of 3 poly4d pieces (396 bytes)"
        raw = s.firmware(1).memory.trajectory.data
        assert raw[:132] == bytes(traj.trajectory[0].pack()) and raw[264:396] == bytes(traj.trajectory[2].pack())
        ok, data = read_mem(cf, traj, 132, 24)
        assert ok and data == raw[132:156]
        # Past the end: the write fails (EIO), nothing changes; cflib reports the failure.
        before = bytes(raw)
        assert write_mem(cf, traj, 4090, bytes(10)) is False
        assert bytes(s.firmware(1).memory.trajectory.data) == before
        assert write_mem(cf, traj, 4086, bytes(range(10))) is True          # exactly to the end
        ok, _ = read_mem(cf, traj, 4095, 2)
        assert ok is False
        (tester,) = cf.mem.get_mems(MemoryElement.TYPE_MEMORY_TESTER)
        ok, data = read_mem(cf, tester, 300, 20)
        assert ok and data == bytes((300 + i) & 0xFF for i in range(20))
        (eeprom,) = cf.mem.get_mems(MemoryElement.TYPE_I2C)
        assert write_mem(cf, eeprom, M.EEPROM_SIZE - 2, b"abc") is False
