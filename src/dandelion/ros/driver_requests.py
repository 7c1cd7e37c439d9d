"""The service type and request the swarm node sends the crazyflie node for one DriverAction.

Takeoff and land are Crazyswarm's dandelion/Takeoff and dandelion/Land with every field 0: all drones of the
call (groupMask 0), and the crazyflie node's own ~takeoff_height_m, ~takeoff_duration_s and ~land_duration_s
(a height or duration of 0 means the node's default; a land's height 0 is the floor). The emergency stop, for
every drone or one drone's (/<name>/emergency), is std_srvs/Trigger. docs/driver.md "Scripted flights" states the rule.
"""
from std_srvs.srv import Trigger, TriggerRequest

from dandelion.core.supervisor import DriverKind
from dandelion.srv import Land, LandRequest, Takeoff, TakeoffRequest


def driver_request(kind: str):
    """(service class, request) for a DriverKind."""
    if kind in (DriverKind.TAKEOFF, DriverKind.TAKEOFF_DRONE):
        return Takeoff, TakeoffRequest(groupMask=0, height=0.0)
    if kind in (DriverKind.LAND, DriverKind.LAND_DRONE):
        return Land, LandRequest(groupMask=0, height=0.0)
    if kind in (DriverKind.EMERGENCY_STOP, DriverKind.EMERGENCY_DRONE):
        return Trigger, TriggerRequest()
    raise ValueError(f"unknown driver action {kind!r}")
