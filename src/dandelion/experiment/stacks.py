"""Stacks that fly the square and return a RunLog. The metrics, tables and plots never see which one ran.

``headless``: the control core's objects (make_follow_controller, SafetyFilter, VelocityEstimator) in a
loop with the shared drone model (dandelion.core.dynamics.DroneDynamics), faster than real time, with
mocap noise and the two pipeline latencies (mocap → controller, setpoint → drone) modelled as delays.
Another stack (e.g. ``ros``: the same square through the ROS nodes and software Crazyflies, in real time)
registers itself in STACKS with the same ``fly(controller, config, seed) -> RunLog`` signature.
"""
import abc
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from dandelion.core.controllers import make_follow_controller
from dandelion.core.dynamics import DroneDynamics, DroneModelParams
from dandelion.core.estimation import VelocityEstimator
from dandelion.core.formation import formation_offsets
from dandelion.core.params import ControlParams, FollowParams
from dandelion.core.safety import SafetyFilter
from dandelion.core.setpoint import SetpointMode
from dandelion.experiment.metrics import RunLog
from dandelion.experiment.trajectory import SquareTrajectory

PIPELINES = {"ideal": (0.0, 0.0), "lab": (0.030, 0.050)}   # (mocap → controller, setpoint → drone) s


@dataclass(frozen=True)
class SquareConfig:
    """Everything a run depends on (printed into results.json as 'parameters')."""
    params: ControlParams = field(default_factory=ControlParams)
    trajectory: SquareTrajectory = field(default_factory=SquareTrajectory)
    drone: DroneModelParams = field(default_factory=DroneModelParams)
    mocap_noise_m: float = 0.001
    mocap_latency_s: float = 0.0
    setpoint_latency_s: float = 0.0
    tail_s: float = 0.0          # extra logged time after the last corner pause

    @property
    def rate_hz(self) -> float:
        return self.params.follow.loop_rate_hz

    def with_mode(self, mode) -> "SquareConfig":
        f = replace(self.params.follow, setpoint_mode=SetpointMode.parse(mode))
        return replace(self, params=replace(self.params, follow=f))

    def with_tracking(self, tracking) -> "SquareConfig":
        """The same config with follow.tracking set (paper | steady | feedforward), validated."""
        f = FollowParams.from_dict({"tracking": tracking}, "--follow")
        return replace(self, params=replace(self.params, follow=replace(self.params.follow, tracking=f.tracking)))

    def describe(self) -> dict:
        p, tr = self.params, self.trajectory
        return {
            "impedance": {"M_kg": p.impedance.mass_kg, "D_Ns_m": p.impedance.damping_ns_m,
                          "K_N_m": p.impedance.stiffness_n_m, "K_v_Ns_m": p.impedance.velocity_gain_ns_m,
                          "force_sign": p.impedance.force_sign,
                          "lag_per_link_s": p.impedance.velocity_gain_ns_m / p.impedance.stiffness_n_m},
            "apf": vars(p.apf) if hasattr(p.apf, "__dict__") else str(p.apf),
            "safety": {k: getattr(p.safety, k) for k in p.safety.__dataclass_fields__},
            "formation_offsets_m": formation_offsets(len(p.formation.offsets_m), p.formation).tolist(),
            "loop_rate_hz": self.rate_hz, "velocity_window_s": p.follow.velocity_window_s,
            "hand_accel_tau_s": p.follow.hand_accel_tau_s, "tracking": p.follow.tracking,
            "predict_s": p.follow.predict_s,
            "mocap_noise_m": self.mocap_noise_m, "mocap_latency_s": self.mocap_latency_s,
            "setpoint_latency_s": self.setpoint_latency_s,
            "trajectory": {"side_m": tr.side_m, "accel_m_s2": tr.accel_m_s2, "plateau_m_s": tr.plateau_m_s,
                           "pause_s": tr.pause_s, "laps": tr.laps, "move_s": tr.move_s,
                           "duration_s": tr.duration_s},
            "drone_model": {k: getattr(self.drone, k) for k in self.drone.__dataclass_fields__},
        }


class Stack(abc.ABC):
    name: str

    @abc.abstractmethod
    def fly(self, controller: str, config: SquareConfig, seed: int) -> RunLog:
        """Fly one run of the square with the named follow controller; return the mocap log."""


class HeadlessStack(Stack):
    """The pure-core loop with the simulated closed-loop drones; deterministic for a given seed."""
    name = "headless"

    def fly(self, controller: str, config: SquareConfig, seed: int, on_tick=None, on_trim=None) -> RunLog:
        """on_tick(t_s, controller), if given, is called before each controller step (disturbances); the
        log then also holds the safety-filtered setpoints (RunLog.setpoints). on_trim(t_s, controller,
        raw, filtered, notes, drone_m, hand_m, hand_vel), if given, is called at every tick the safety
        filter intervened (notes: its (kind, message) pairs; raw and filtered Setpoints)."""
        p = config.params
        dt = 1.0 / config.rate_hz
        offsets = formation_offsets(len(p.formation.offsets_m), p.formation)
        n = offsets.shape[0]
        traj = config.trajectory
        steps = int(round((traj.duration_s + config.tail_s) / dt)) + 1
        t_all = np.arange(steps) * dt
        hand_true, _ = traj.sample(t_all)
        rng = np.random.default_rng([seed, 1])
        plant = DroneDynamics(hand_true[0] + offsets, config.drone, seed=seed)
        plant.motors_on[:] = True
        ctrl = make_follow_controller(controller, p, offsets)
        safety = SafetyFilter(p.safety)
        hand_est = VelocityEstimator(p.follow.velocity_window_s)
        # Drone velocities are estimated only for a controller that reads them (none of the built-in ones).
        drone_est = VelocityEstimator(p.follow.velocity_window_s) if ctrl.uses_drone_velocity else None
        k_mocap = int(round(config.mocap_latency_s / dt))
        k_sp = int(round(config.setpoint_latency_s / dt))
        noise = config.mocap_noise_m
        # Mocap as logged at the capture instant (what any stack can record), and what the controller gets
        # k_mocap ticks later.
        log_hand = hand_true + rng.normal(0.0, noise, hand_true.shape)
        # The drones' mocap noise for the whole run in one draw: the same stream as one (n, 3) draw per tick.
        drone_noise = rng.normal(0.0, noise, (steps, n, 3))
        log_drones = np.empty((steps, n, 3))
        sp_queue = deque()
        on_hand = np.full(n, 0 if ctrl.builds_on_hand else -1)
        log_sp = np.empty((steps, n, 3)) if on_tick is not None else None
        ctrl.reset(0.0, log_hand[0], plant.position)
        t_list = t_all.tolist()
        for k in range(steps):
            np.add(plant.position, drone_noise[k], out=log_drones[k])
            j = max(0, k - k_mocap)
            t_cap = t_list[j]
            hand_m = log_hand[j]
            drone_m = log_drones[j]
            hv = hand_est.update(t_cap, hand_m)
            dv = drone_est.update(t_cap, drone_m) if drone_est is not None else None
            if on_tick is not None:
                on_tick(t_list[k], ctrl)
            sp = ctrl.step(t_list[k], hand_m, hv, drone_m, dv)
            raw = sp
            # as the swarm node passes it
            sp, _ = safety.apply(sp, drone_m, hand_m, dt, hand_vel=hv, hand_rows=on_hand)
            if on_trim is not None and safety.notes:
                on_trim(t_list[k], ctrl, raw, sp, list(safety.notes), drone_m, hand_m, hv)
            if log_sp is not None:
                log_sp[k] = sp.position
            sp_queue.append(sp)
            applied = sp_queue[0] if len(sp_queue) > k_sp else None
            if len(sp_queue) > k_sp:
                sp_queue.popleft()
            if applied is None:
                plant.step(dt)           # nothing arrived yet: the drone holds (its own position setpoint)
            else:
                plant.step(dt, *applied.effective())
        return RunLog(t_all, log_hand, log_drones, offsets, controller=controller,
                      setpoint_mode=p.follow.setpoint_mode.value, seed=seed, safety_counts=dict(safety.counts),
                      setpoints=log_sp)


STACKS = {"headless": HeadlessStack}
