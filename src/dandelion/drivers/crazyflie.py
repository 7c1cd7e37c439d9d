"""The cflib Crazyflie the driver flies: cflib's own class with link errors handled off the reporting thread,
made through a factory (cflib's ``Swarm(uris, factory=...)`` idiom) so tests can hand the driver a fake one.

cflib 0.1.34 calls the link-error callback from wherever the error shows: its receive thread, or the thread
whose ``send_packet`` failed, which still holds the Crazyflie's ``_send_lock`` (UdpDriver.send_packet on a
closed socket). The callback runs the ``disconnected`` callbacks, and ``link_statistics.stop`` joins cflib's
latency-ping thread, which may be waiting for that very lock: the sender deadlocks, and with it whatever it
held (the driver's streaming thread, so every other drone's setpoints stopped and their supervisors locked:
seen in tests/unit/test_driver_faults.py when a drone died mid-stream). DeferredLinkErrorCrazyflie queues
every link error to one worker thread per Crazyflie, which runs cflib's handler after the reporting thread
has let go; the errors are handled one after the other (the first one in CONNECTED state is the
connection_lost, later ones find the link already down), and the worker ends when the queue is empty.

cflib is imported only when the first Crazyflie is made (``import_cflib`` keeps the process's warning filters).
"""
import logging
import os
import threading
from typing import Optional

from dandelion.warning_filters import import_cflib

log = logging.getLogger(__name__)

_crtp_ready = False
_crtp_lock = threading.Lock()


def init_cflib():
    """cflib.crtp.init_drivers() once per process (it scans nothing; it only registers the drivers)."""
    global _crtp_ready
    with _crtp_lock:
        if not _crtp_ready:
            import_cflib("cflib.crtp").init_drivers()
            _crtp_ready = True


_CF_CLASS = None


def deferred_link_error_crazyflie():
    """The class DeferredLinkErrorCrazyflie (a cflib Crazyflie subclass), built on first use."""
    global _CF_CLASS
    if _CF_CLASS is None:
        Crazyflie = import_cflib("cflib.crazyflie").Crazyflie

        class DeferredLinkErrorCrazyflie(Crazyflie):
            def __init__(self, *args, **kwargs):
                self._link_errors = []          # reported, not yet handled; [0] is being handled
                self._link_errors_lock = threading.Lock()
                super().__init__(*args, **kwargs)

            def _link_error_cb(self, errmsg):
                with self._link_errors_lock:
                    self._link_errors.append(errmsg)
                    if len(self._link_errors) > 1:
                        return  # the worker is running and will take it
                threading.Thread(target=self._drain_link_errors, name="cf-link-error", daemon=True).start()

            def _drain_link_errors(self):
                while True:
                    with self._link_errors_lock:
                        if not self._link_errors:
                            return
                        errmsg = self._link_errors[0]
                    try:
                        Crazyflie._link_error_cb(self, errmsg)
                    except Exception:
                        log.exception("cflib's link-error handler failed")
                    with self._link_errors_lock:
                        self._link_errors.pop(0)

        _CF_CLASS = DeferredLinkErrorCrazyflie
    return _CF_CLASS


class CrazyflieFactory:
    """Makes the driver's Crazyflies: ``construct(uri)`` returns a DeferredLinkErrorCrazyflie sharing one TOC
    cache directory (``rw_cache``; None or "" = no cache). Anything with ``construct(uri)`` returning an
    object with the Crazyflie's interface can stand in (tests/unit/test_driver_logic.py's fake link)."""

    def __init__(self, rw_cache: Optional[str] = None):
        self.rw_cache = os.path.expanduser(rw_cache) if rw_cache else None

    def construct(self, uri: str):
        init_cflib()
        if self.rw_cache:
            os.makedirs(self.rw_cache, exist_ok=True)
        return deferred_link_error_crazyflie()(ro_cache=None, rw_cache=self.rw_cache)
