"""CRTP port 2 (parameters) of the software Crazyflie: the stock param TOC, its values, and the
firmware's answers to TOC, read, write and misc requests (set by name, extended type, default value,
persistent store / get state / clear).

The TOC is the stock Crazyflie 2.1 one (stock_toc.py, generated from crazyflie-firmware). Each param has
two values the firmware tells apart: the *default* (the C variable's static initializer, answered by
MISC_GET_DEFAULT_VALUE and persistent-get-state) and the value *after boot* (the default, unless the
firmware's init code sets it: e.g. the auto-selected estimator and controller, the deck-detected flags,
the effect count; BOOT_VALUES below). Read-only params have no default (ENOENT), as in param_logic.c.
"""
import json
import logging
import math
import os
import struct
import threading

from . import protocol as P
from . import stock_toc

log = logging.getLogger(__name__)

# cflib param.py: misc channel commands.
MISC_SETBYNAME, MISC_VALUE_UPDATED, MISC_GET_EXTENDED_TYPE, MISC_PERSISTENT_STORE, \
    MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR, MISC_GET_DEFAULT_VALUE, MISC_GET_EXTENDED_TYPE_V2, \
    MISC_GET_DEFAULT_VALUE_V2 = range(9)
PERSISTENT_NOT_STORED, PERSISTENT_STORED = 0, 1

# What the stock firmware's init code leaves in a param that differs from its static initializer, on a
# Crazyflie 2.1 carrying the buzzer deck (the sim's vibromotor driver).
BOOT_VALUES = {
    "stabilizer.estimator": 1,      # auto-select picks the complementary filter (no positioning deck)
    "stabilizer.controller": 1,     # auto-select picks PID
    "deck.bcBuzzer": 1,             # the buzzer deck is detected
    "cpu.flash": 1024,              # kB of flash of the STM32F405
    "firmware.revision0": 0x64616E64,   # "dand": the sim, not a Bitcraze build
    "firmware.revision1": 0,
    "firmware.modified": 1,
}


def stock_entries(n_effects: int):
    """[(TocEntry, boot value)] of the stock param TOC, and {full name: default value}."""
    out, defaults = [], {}
    for group, name, code, persistent, default, _cb in stock_toc.PARAMS:
        e = P.TocEntry(group, name, code & 0x0F, read_only=bool(code & P.PARAM_RO),
                       core=bool(code & P.PARAM_CORE), persistent=persistent)
        full = e.full_name
        defaults[full] = default
        boot = BOOT_VALUES.get(full, default)
        if full == "sound.neffect":
            boot = n_effects
        out.append((e, boot))
    return out, defaults


class PersistentStore:
    """The storage of one drone's persistent params (the firmware keeps them in its EEPROM under
    "prm/<group>.<name>"): kept for the life of the store, so a reboot finds them; with ``path`` also in
    a JSON file shared by the drones of a server ({drone: {param: value}}), rewritten on each change."""

    _file_lock = threading.Lock()

    def __init__(self, drone: str = "", path: str = None):
        self.drone = drone
        self.path = path
        self.values = {}
        if path and os.path.exists(path):
            try:
                with open(path) as f:
                    data = json.load(f)
                got = data.get(drone, {}) if isinstance(data, dict) else {}
                self.values = {str(k): v for k, v in got.items() if isinstance(v, (int, float))}
            except (OSError, ValueError) as exc:
                log.warning("%s: persistent params file %s unreadable (%s); starting empty", drone, path, exc)

    def fetch(self, name):
        return self.values.get(name)

    def store(self, name, value):
        self.values[name] = value
        self._save()
        return True

    def clear(self, name):
        self.values.pop(name, None)
        self._save()
        return True

    def _save(self):
        if not self.path:
            return
        with self._file_lock:
            data = {}
            try:
                with open(self.path) as f:
                    data = json.load(f)
            except (OSError, ValueError):
                data = {}
            if not isinstance(data, dict):
                data = {}
            data[self.drone] = self.values
            tmp = self.path + ".tmp"
            with open(tmp, "w") as f:
                json.dump(data, f, indent=1, sort_keys=True)
            os.replace(tmp, self.path)


class ParamPort:
    """Port 2 of one drone. ``fw`` is the DroneFirmware (values in fw.params, applied by fw._apply_param)."""

    def __init__(self, fw, defaults: dict, store: PersistentStore):
        self.fw = fw
        self.toc = fw.param_toc
        self.defaults = [defaults.get(e.full_name, fw.params[i]) for i, e in enumerate(self.toc.entries)]
        self.store = store

    def load_stored(self):
        """At boot, the firmware sets every persistent param found in storage (paramLogicStorageInit)."""
        for name, value in list(self.store.values.items()):
            i = self.toc.index.get(name)
            if i is not None and self.toc.entries[i].persistent:
                self.fw._apply_param(i, value)

    def _bytes(self, i, value):
        return struct.pack(self.toc.fmt(i), value)

    def handle(self, ch, p, now):
        fw, toc = self.fw, self.toc
        if ch == 0:
            return fw._toc(toc, P.PORT_PARAM, p)
        if ch == 1:          # read: [u16 id] -> [u16 id, 0, value]
            (i,) = struct.unpack_from("<H", p, 0)
            if i >= len(toc):
                return [P.packet(P.PORT_PARAM, 1, struct.pack("<HB", i, P.ENOENT))]
            return [P.packet(P.PORT_PARAM, 1, struct.pack("<HB", i, 0) + fw._param_bytes(i))]
        if ch == 2:
            return self._write(p, now)
        if ch == 3:
            return self._misc(p, now)
        return []

    def _write(self, p, now):
        """[u16 id, value]: applied and echoed. As param_logic.c: unknown id -> [id, ENOENT]; read-only ->
        no answer; the value bytes are taken as the param's type whatever their count (a short value is
        zero-filled here, where the firmware would copy stale buffer bytes), with a warning."""
        fw, toc = self.fw, self.toc
        (i,) = struct.unpack_from("<H", p, 0)
        if i >= len(toc):
            return [P.packet(P.PORT_PARAM, 2, struct.pack("<HB", i, P.ENOENT))]
        e = toc.entries[i]
        if e.read_only:
            fw._warn(("ro", i), "write to read-only param %s ignored (no answer, as the firmware)", e.full_name)
            return []
        fmt = toc.fmt(i)
        size = struct.calcsize(fmt)
        raw = bytes(p[2:2 + size])
        if len(p) - 2 != size:
            fw._warn(("plen", i), "write to %s with %d value bytes, its type has %d; taken as that type",
                     e.full_name, len(p) - 2, size)
            raw = raw.ljust(size, b"\0")
        (v,) = struct.unpack(fmt, raw)
        if isinstance(v, float) and not math.isfinite(v) and not (e.group == "vibro" and fw.vibro):
            fw._warn(("nan", i), "non-finite value written to %s; ignored", e.full_name)
            return [P.packet(P.PORT_PARAM, 2, p)]
        fw._apply_param(i, v, now)
        return [P.packet(P.PORT_PARAM, 2, p)]

    def _misc(self, p, now):
        cmd = p[0]
        if cmd == MISC_SETBYNAME:
            return self._set_by_name(p, now)
        if len(p) < 3:
            return []
        (i,) = struct.unpack_from("<H", p, 1)
        head = bytes(p[:3])
        known = i < len(self.toc)
        e = self.toc.entries[i] if known else None
        if cmd in (MISC_GET_EXTENDED_TYPE, MISC_GET_EXTENDED_TYPE_V2):
            if not known or not e.persistent:
                return [P.packet(P.PORT_PARAM, 3, head + bytes([P.ENOENT]))]
            body = bytes([P.EXTENDED_PERSISTENT]) if cmd == MISC_GET_EXTENDED_TYPE else bytes([0, 1])
            return [P.packet(P.PORT_PARAM, 3, head + body)]
        if cmd in (MISC_GET_DEFAULT_VALUE, MISC_GET_DEFAULT_VALUE_V2):
            if not known or e.read_only:
                return [P.packet(P.PORT_PARAM, 3, head + bytes([P.ENOENT]))]
            status = b"" if cmd == MISC_GET_DEFAULT_VALUE else b"\0"
            return [P.packet(P.PORT_PARAM, 3, head + status + self._bytes(i, self.defaults[i]))]
        if cmd == MISC_PERSISTENT_STORE:
            ok = known and e.persistent and self.store.store(e.full_name, self.fw.params[i])
            return [P.packet(P.PORT_PARAM, 3, head + bytes([0 if ok else P.ENOENT]))]
        if cmd == MISC_PERSISTENT_CLEAR:
            ok = known and self.store.clear(e.full_name)
            return [P.packet(P.PORT_PARAM, 3, head + bytes([0 if ok else P.ENOENT]))]
        if cmd == MISC_PERSISTENT_GET_STATE:
            if not known:
                return [P.packet(P.PORT_PARAM, 3, head + bytes([P.ENOENT]))]
            stored = self.store.fetch(e.full_name)
            body = self._bytes(i, self.defaults[i])
            if stored is None:
                return [P.packet(P.PORT_PARAM, 3, head + bytes([PERSISTENT_NOT_STORED]) + body)]
            return [P.packet(P.PORT_PARAM, 3, head + bytes([PERSISTENT_STORED]) + body + self._bytes(i, stored))]
        self.fw._warn(("misc", cmd), "unknown param misc command %d", cmd)
        return []

    def _set_by_name(self, p, now):
        """[0, group\\0, name\\0, type, value] -> [0, group\\0, name\\0, error]: ENOENT unknown, EINVAL the
        type byte is not the param's, EACCES read-only, 0 applied (param_logic.c paramSetByName)."""
        body = bytes(p[1:])
        if body.count(b"\0") < 2:
            raise ValueError("set-by-name packet without group and name")
        g_end = body.index(b"\0")
        n_end = body.index(b"\0", g_end + 1)
        group, name = body[:g_end].decode(errors="replace"), body[g_end + 1:n_end].decode(errors="replace")
        head = bytes(p[:1 + n_end + 1])
        full = f"{group}.{name}"
        i = self.toc.index.get(full)
        if i is None:
            self.fw._warn(("byname", full), "set-by-name of unknown param %s", full)
            return [P.packet(P.PORT_PARAM, 3, head + bytes([P.ENOENT]))]
        e = self.toc.entries[i]
        t = body[n_end + 1] if len(body) > n_end + 1 else -1
        if t != e.type_code:
            self.fw._warn(("bytype", full), "set-by-name of %s with type %#x, its type is %#x; refused (EINVAL)",
                          full, t, e.type_code)
            return [P.packet(P.PORT_PARAM, 3, head + bytes([P.EINVAL]))]
        if e.read_only:
            return [P.packet(P.PORT_PARAM, 3, head + bytes([P.EACCES]))]
        fmt = self.toc.fmt(i)
        raw = body[n_end + 2:n_end + 2 + struct.calcsize(fmt)].ljust(struct.calcsize(fmt), b"\0")
        (v,) = struct.unpack(fmt, raw)
        self.fw._apply_param(i, v, now)
        return [P.packet(P.PORT_PARAM, 3, head + bytes([0]))]
