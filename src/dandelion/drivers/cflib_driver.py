"""The cflib driver (docs/driver.md), kept as one import for the code that uses it:

| module | what |
|---|---|
| cflib_swarm.py | CflibSwarm: all drones, parallel connect, the scheduler thread, events |
| cflib_drone.py | CflibDrone: one drone's link, flight, streaming, extpos, watchdog |
| vibration.py | Vibromotor, VibrationMode, VibrationActuator: the vibromotor interfaces |
| crazyflie.py | init_cflib, CrazyflieFactory and the DeferredLinkErrorCrazyflie it makes |
"""
from dandelion.compressed_quaternion import decompress_quaternion
from dandelion.drivers.cflib_drone import CflibDrone
from dandelion.drivers.cflib_swarm import CflibSwarm
from dandelion.drivers.crazyflie import CrazyflieFactory, init_cflib
from dandelion.drivers.vibration import VibrationActuator, VibrationMode, Vibromotor

__all__ = ["CflibDrone", "CflibSwarm", "CrazyflieFactory", "VibrationActuator", "VibrationMode", "Vibromotor",
           "decompress_quaternion", "init_cflib"]
