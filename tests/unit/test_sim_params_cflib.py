"""The stock parameter TOC of the software Crazyflie through the real cflib 0.1.34 over UDP: every param
read back with its value after boot and its firmware default, persistent params (store, get state,
clear, kept across a reboot and in a file), set-by-name with a wrong type, led.bitmask.

Each test starts its own sim on free ports. No assertion depends on wall-clock speed.
"""
import json
import struct
import threading

import pytest

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
from cflib.crtp.crtpstack import CRTPPort

from dandelion.sim import stock_toc
from dandelion.sim.params import BOOT_VALUES
from dandelion.sim import protocol as P
from dandelion.sim.testing import wait_until

cflib.crtp.init_drivers()


def expected_text(code, value):
    """cflib keeps param values as the text of the unpacked value."""
    fmt = P.PARAM_TYPES[code & 0x0F]
    return str(struct.unpack(fmt, struct.pack(fmt, value))[0])


def call_and_wait(fn, *args, timeout_s=10.0):
    """Call a cflib param function that answers through a callback(name, result); return the result."""
    got, ev = [], threading.Event()
    fn(*args, lambda name, result: (got.append(result), ev.set()))
    assert ev.wait(timeout_s), f"no answer to {fn.__name__}{args}"
    return got[0]


def test_every_stock_param_reads_back_with_its_boot_value_and_default(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.wait_for_params()
        p = scf.cf.param
        names = {f"{g}.{n}" for g, n, *_ in stock_toc.PARAMS}
        in_toc = {f"{g}.{n}" for g in p.toc.toc for n in p.toc.toc[g]}
        assert in_toc == names, "cflib's param TOC is the stock one"
        wrong = []
        for group, name, code, persistent, default, _cb in stock_toc.PARAMS:
            full = f"{group}.{name}"
            want = BOOT_VALUES.get(full, default) if full != "sound.neffect" else 14
            if group == "cpu" and name.startswith("id"):
                want = s.param(1, full)                   # the MCU's unique id, per drone
                assert want != 0
            if p.get_value(full) != expected_text(code, want):
                wrong.append((full, p.get_value(full), want))
            el = p.toc.get_element_by_complete_name(full)
            assert el.is_persistent() == persistent, full
            assert (el.access == el.RO_ACCESS) == bool(code & P.PARAM_RO), full
        assert not wrong, wrong
        # The script: every param, then these two by name.
        assert p.get_value("pid_attitude.pitch_kd") == "0.0"
        assert p.get_value("cpu.flash") == "1024"
        # Defaults as the firmware answers them (MISC_GET_DEFAULT_VALUE_V2): the static initializer,
        # None for a read-only param.
        for full, want in (("pid_attitude.roll_kp", 6.0), ("hlCommander.vland", 0.5),
                           ("stabilizer.estimator", 0), ("sound.freq", 4000)):
            assert call_and_wait(p.get_default_value, full) == pytest.approx(want), full
        assert call_and_wait(p.get_default_value, "cpu.flash") is None


def test_persistent_params_store_state_clear_and_survive_a_reboot(sim, tmp_path):
    path = str(tmp_path / "persistent.json")
    s = sim(1, persistent_params_path=path)
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.wait_for_params()
        p = scf.cf.param
        st = call_and_wait(p.persistent_get_state, "pid_attitude.roll_kp")
        assert (st.is_stored, st.default_value, st.stored_value) == (False, 6.0, None)
        p.set_value("pid_attitude.roll_kp", 7.5)
        assert wait_until(lambda: s.param(1, "pid_attitude.roll_kp") == 7.5)
        assert call_and_wait(p.persistent_store, "pid_attitude.roll_kp") is True
        st = call_and_wait(p.persistent_get_state, "pid_attitude.roll_kp")
        assert (st.is_stored, st.default_value, st.stored_value) == (True, 6.0, 7.5)
        with pytest.raises(AttributeError):
            p.persistent_store("stabilizer.estimator")        # not persistent: cflib refuses
    assert json.load(open(path))["cf1"] == {"pid_attitude.roll_kp": 7.5}
    s.reboot(1)
    assert s.param(1, "pid_attitude.roll_kp") == 7.5, "a stored value is loaded at boot"
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.wait_for_params()
        p = scf.cf.param
        assert p.get_value("pid_attitude.roll_kp") == "7.5"
        assert call_and_wait(p.persistent_clear, "pid_attitude.roll_kp") is True
        st = call_and_wait(p.persistent_get_state, "pid_attitude.roll_kp")
        assert st.is_stored is False
    s.reboot(1)
    assert s.param(1, "pid_attitude.roll_kp") == 6.0
    # A second server reading the same file starts with what is stored there (nothing, now).
    assert json.load(open(path))["cf1"] == {}


def test_set_by_name_with_the_wrong_type_is_refused_as_the_firmware(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0]) as scf:
        scf.wait_for_params()
        answers = []

        def on_param(pk):
            if pk.channel == 3 and pk.data[0] == 0:
                answers.append(bytes(pk.data))
        scf.cf.add_port_callback(CRTPPort.PARAM, on_param)
        scf.cf.param.set_value_raw("sound.freq", 0x0A, 77)          # uint32 to a uint16 param
        assert wait_until(lambda: len(answers) == 1)
        assert answers[0] == b"\0sound\0freq\0" + bytes([P.EINVAL])
        assert s.param(1, "sound.freq") == 4000
        scf.cf.param.set_value_raw("sound.freq", 0x09, 77)          # the right type
        assert wait_until(lambda: len(answers) == 2)
        assert answers[1][-1] == 0 and s.param(1, "sound.freq") == 77
        scf.cf.param.set_value_raw("cpu.flash", 0x09, 1)            # read-only
        assert wait_until(lambda: len(answers) == 3) and answers[2][-1] == P.EACCES
        scf.cf.param.set_value_raw("no.such", 0x08, 1)
        assert wait_until(lambda: len(answers) == 4) and answers[3][-1] == P.ENOENT


def test_led_bitmask_is_in_the_toc_and_acts(sim):
    s = sim(1)
    with SyncCrazyflie(s.uris[0], cf=Crazyflie()) as scf:
        scf.wait_for_params()
        scf.cf.param.set_value("led.bitmask", 0x8F)
        assert wait_until(lambda: s.firmware(1).led_bitmask == 0x8F)
        assert scf.cf.param.get_value("led.bitmask") == "143"
