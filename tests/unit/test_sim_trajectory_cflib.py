"""A figure-8 uploaded to the trajectory memory and flown with the high-level commander, all through the
real cflib 0.1.34 over UDP, as a lab script does it: Vicon-like extpos, Kalman estimator, upload,
define_trajectory, takeoff, start_trajectory (relative), land. The drone's true path is compared with
the curve itself (not with the sim's planner), at the sim's physics time, so host stalls do not count."""
import threading
import time

import numpy as np

import cflib.crtp
from cflib.crazyflie.mem import MemoryElement
from cflib.crazyflie.mem.trajectory_memory import Poly4D
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from dandelion.sim.figure8 import figure8_pieces, figure8_point
from dandelion.sim.testing import wait_until

cflib.crtp.init_drivers()


def mocap(scf, s, stop):
    """Send the true position as extpos at 50 Hz (what the driver does from Vicon)."""
    while not stop.is_set():
        scf.cf.extpos.send_extpos(*s.truth().position[0].tolist())
        time.sleep(0.02)


def test_upload_and_fly_a_figure8_within_5cm(sim):
    s = sim(1, initial_positions=[[0.5, 0.5, 0.0]])
    pieces = figure8_pieces()
    with SyncCrazyflie(s.uris[0]) as scf:
        cf = scf.cf
        stop = threading.Event()
        feeder = threading.Thread(target=mocap, args=(scf, s, stop), daemon=True)
        feeder.start()
        try:
            cf.param.set_value("stabilizer.estimator", 2)
            cf.param.set_value("kalman.resetEstimation", 1)
            (traj,) = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
            traj.trajectory = [Poly4D(d, *(Poly4D.Poly(c[:, k].tolist()) for k in range(4))) for c, d in pieces]
            assert traj.write_data_sync()
            hl = cf.high_level_commander
            hl.define_trajectory(7, 0, len(pieces))
            hl.takeoff(0.6, 2.0)
            fw = s.firmware(1)
            assert wait_until(lambda: fw.planner.finished(s.now()) and s.truth().position[0][2] > 0.55, 15.0)
            time.sleep(0.5)
            p0 = fw.planner.evaluate(s.now()).pos.copy()
            hl.start_trajectory(7, relative_position=True)
            assert wait_until(lambda: fw.planner._is_trajectory, 5.0), "the trajectory started"
            t0 = fw.planner._t0
            err, seen = [], set()
            while True:
                tr = s.truth()
                t = tr.physics_time_s - t0
                if t > 12.0:
                    break
                if t >= 0 and round(t, 2) not in seen:
                    seen.add(round(t, 2))
                    x, y = figure8_point(t)
                    err.append(float(np.linalg.norm(tr.position[0] - (p0 + [x, y, 0.0]))))
                time.sleep(0.01)
            assert len(err) > 200, "sampled the whole flight"
            assert max(err) < 0.05, f"tracked within 5 cm (max {max(err):.3f} m, mean {np.mean(err):.3f} m)"
            hl.land(0.0, 2.0)
            assert wait_until(lambda: not s.truth().motors_on[0], 15.0), "motors stop when the land ends"
        finally:
            stop.set()
            feeder.join(1.0)
