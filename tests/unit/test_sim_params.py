"""Port 2 of the software Crazyflie byte by byte, in stepped time (no sockets): the stock TOC's flags,
the misc channel's answers (extended type, default value V1/V2, persistent store/state/clear,
set by name) as crazyflie-firmware's param_logic.c gives them, and the TOC CRCs."""
import struct

from dandelion.sim import protocol as P
from dandelion.sim import stock_toc
from dandelion.sim.tocs import STOCK_DEFAULTS, build_tocs
from dandelion.sim.params import PersistentStore
from dandelion.sim.server import SimServer


def new(**kw):
    return SimServer(1, base_port=0, **kw)


def misc(cmd, i):
    return P.packet(P.PORT_PARAM, 3, struct.pack("<BH", cmd, i))


def test_the_stock_toc_as_generated_from_the_recorded_release():
    assert stock_toc.RELEASE and len(stock_toc.COMMIT) == 40
    log_toc, param_toc, boot = build_tocs()
    assert len(param_toc) == len(stock_toc.PARAMS) and len(log_toc) == len(stock_toc.LOGS)
    for name in ("pid_attitude.pitch_kd", "cpu.flash", "led.bitmask", "ctrlMel.kp_xy", "kalman.pNAcc_xy",
                 "hlCommander.vtoff", "supervisor.tmblChckEn", "motorPowerSet.enable"):
        assert name in param_toc.index, name
    for name in ("stateEstimate.x", "pm.vbat", "supervisor.info", "ctrltarget.x", "motor.m1", "kalman.stateX"):
        assert name in log_toc.index, name
    # TOC items carry the firmware's type byte: core, read-only and the extended bit of a persistent param.
    i = param_toc.index["pid_attitude.roll_kp"]
    assert param_toc.item(i)[3] == P.P_FLOAT | P.PARAM_EXTENDED
    i = param_toc.index["cpu.flash"]
    assert param_toc.item(i)[3] == P.P_UINT16 | P.PARAM_CORE | P.PARAM_RO


def test_crcs_stable_and_distinct_per_kind():
    a_log, a_par, _ = build_tocs()
    b_log, b_par, _ = build_tocs()
    assert (a_log.crc, a_par.crc) == (b_log.crc, b_par.crc)
    assert a_log.crc != a_par.crc
    assert build_tocs(firmware="dandelion")[1].crc not in (a_par.crc, a_log.crc)


def test_extended_type_and_default_value_v1_v2():
    s = new()
    toc = s.param_toc
    kp = toc.index["pid_attitude.roll_kp"]
    est = toc.index["stabilizer.estimator"]
    flash = toc.index["cpu.flash"]
    assert s.inject(1, misc(7, kp)) == [P.packet(2, 3, struct.pack("<BHBB", 7, kp, 0, 1))]
    assert s.inject(1, misc(2, kp)) == [P.packet(2, 3, struct.pack("<BHB", 2, kp, 1))]
    assert s.inject(1, misc(7, est)) == [P.packet(2, 3, struct.pack("<BHB", 7, est, P.ENOENT))]
    assert s.inject(1, misc(8, kp)) == [P.packet(2, 3, struct.pack("<BHBf", 8, kp, 0, 6.0))]
    assert s.inject(1, misc(6, kp)) == [P.packet(2, 3, struct.pack("<BHf", 6, kp, 6.0))]
    # The default is the static initializer (0: auto-select), the value after boot what init chose (1).
    assert s.inject(1, misc(8, est)) == [P.packet(2, 3, struct.pack("<BHBB", 8, est, 0, 0))]
    assert s.param(1, "stabilizer.estimator") == 1
    assert s.inject(1, misc(8, flash)) == [P.packet(2, 3, struct.pack("<BHB", 8, flash, P.ENOENT))]
    assert s.inject(1, misc(8, 9999)) == [P.packet(2, 3, struct.pack("<BHB", 8, 9999, P.ENOENT))]


def test_persistent_store_state_clear_bytes():
    s = new()
    toc = s.param_toc
    kp = toc.index["pid_attitude.roll_kp"]
    est = toc.index["stabilizer.estimator"]
    assert s.inject(1, misc(4, kp)) == [P.packet(2, 3, struct.pack("<BHBf", 4, kp, 0, 6.0))]
    s.inject(1, P.packet(2, 2, struct.pack("<Hf", kp, 5.0)))
    assert s.inject(1, misc(3, kp)) == [P.packet(2, 3, struct.pack("<BHB", 3, kp, 0))]
    assert s.inject(1, misc(4, kp)) == [P.packet(2, 3, struct.pack("<BHBff", 4, kp, 1, 6.0, 5.0))]
    assert s.inject(1, misc(3, est)) == [P.packet(2, 3, struct.pack("<BHB", 3, est, P.ENOENT))], \
        "storing a param that is not persistent fails"
    assert s.inject(1, misc(5, kp)) == [P.packet(2, 3, struct.pack("<BHB", 5, kp, 0))]
    assert s.inject(1, misc(4, kp))[0][4] == 0
    assert s.inject(1, misc(3, 9999)) == [P.packet(2, 3, struct.pack("<BHB", 3, 9999, P.ENOENT))]


def test_persistent_file_is_read_by_a_new_server(tmp_path):
    path = str(tmp_path / "p.json")
    a = new(persistent_params_path=path)
    kp = a.param_toc.index["pid_rate.roll_kp"]
    a.inject(1, P.packet(2, 2, struct.pack("<Hf", kp, 111.0)))
    a.inject(1, misc(3, kp))
    b = new(persistent_params_path=path)
    assert b.param(1, "pid_rate.roll_kp") == 111.0
    assert PersistentStore("cf1", path).fetch("pid_rate.roll_kp") == 111.0
    (tmp_path / "bad.json").write_text("{not json")
    c = new(persistent_params_path=str(tmp_path / "bad.json"))      # warned, starts empty
    assert c.param(1, "pid_rate.roll_kp") == STOCK_DEFAULTS["pid_rate.roll_kp"] != 111.0


def test_set_by_name_answers():
    s = new()

    def byname(group, name, t, value_bytes):
        return P.packet(2, 3, b"\0" + group + b"\0" + name + b"\0" + bytes([t]) + value_bytes)
    head = b"\0sound\0freq\0"
    assert s.inject(1, byname(b"sound", b"freq", 0x09, struct.pack("<H", 500))) == [P.packet(2, 3, head + b"\0")]
    assert s.param(1, "sound.freq") == 500
    assert s.inject(1, byname(b"sound", b"freq", 0x08, b"\x05")) == [P.packet(2, 3, head + bytes([P.EINVAL]))]
    assert s.param(1, "sound.freq") == 500
    (r,) = s.inject(1, byname(b"cpu", b"flash", 0x09, b"\x01\x00"))
    assert r[-1] == P.EACCES and s.param(1, "cpu.flash") == 1024
    (r,) = s.inject(1, byname(b"no", b"such", 0x08, b"\x01"))
    assert r[-1] == P.ENOENT
    assert s.inject(1, P.packet(2, 3, b"\0nozero")) == [], "malformed: ignored, not crashed"


def test_enhighlevel_is_deprecated_and_does_not_gate_the_hl_commander():
    from dandelion.sim import testing as T
    s = new()
    assert s.param(1, "commander.enHighLevel") == 0
    (ack,) = s.inject(1, T.takeoff(0.5, 1.0))
    assert ack[-1] == 0
    for _ in range(150):
        s.step(0.01)
    assert s.truth().position[0][2] > 0.3


def test_motor_power_set_drives_the_motors_open_loop():
    from dandelion.sim import testing as T
    s = new()
    toc = s.param_toc
    s.inject(1, T.param_write(toc, "motorPowerSet.m1", 20000))
    s.step(0.5)
    assert not s.truth().motors_on[0], "m1 alone does nothing until motorPowerSet.enable"
    s.inject(1, T.param_write(toc, "motorPowerSet.enable", 2))      # all motors at m1
    s.step(0.5)
    t = s.truth()
    assert t.motors_on[0] and t.position[0][2] == 0.0, "below hover thrust: spinning on the ground"
    s.inject(1, T.param_write(toc, "motorPowerSet.m1", 45000))
    s.step(0.5)
    assert s.truth().position[0][2] > 0.05, "above hover thrust: it lifts off"
    s.inject(1, T.param_write(toc, "motorPowerSet.enable", 0))
    s.step(0.2)
    assert not s.truth().motors_on[0]
