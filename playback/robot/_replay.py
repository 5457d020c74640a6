"""Replay a desired paddle trajectory on the simulated humanoid arm (pybullet, headless).

Pipeline of :func:`replay`:

1. resample the desired paddle pose (table frame) at the control rate (200 Hz = the paper's 5 ms
   servo);
2. clip targets the arm cannot reach (wrist centre outside the shoulder's reach shell) to the
   workspace, with a warning listing the times;
3. closed-loop inverse kinematics at each control step: ẋ = ẋ_d + K (x_d − x) with
   x the paddle pose of the commanded joints, W from :mod:`playback.robot._weighting`, joint velocities from
   the :class:`~playback.robot.LagrangianNetwork` (warm-started); a joint past its velocity
   limit runs at the limit with the others meeting the task where they can (else all are scaled
   down), joints kept inside their limits;
4. time scaling: if the joint velocities of step 3 exceed ``velocity_margin`` × the limits, the
   desired trajectory is slowed down uniformly (t → t0 + s (t − t0)) and step 3 is repeated;
5. dynamics: a second pybullet client steps the arm under gravity with position control of the
   7 joints (the target moves along the commanded segment at every physics step, with the
   segment's velocity as feed-forward; motor torques bounded by the URDF efforts); the paddle
   pose is read from pybullet's link state of the paddle link and the arm–body distance from
   ``getClosestPoints``.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mocap.base import InputError, Trajectory, smoothstep, write_csv, write_text
from mocap.base import rotations as quat
from patterns.export import select_pattern, servo_trajectory

from ._arm import Arm
from ._dynamics import simulate_dynamics, windowed_dynamics
from ._ik import IKController, IKResult

REPLAY_COLUMNS = (["t"] + [f"q{i}" for i in range(1, 8)]
                  + ["px_des", "py_des", "pz_des", "qw_des", "qx_des", "qy_des", "qz_des",
                     "px", "py", "pz", "qw", "qx", "qy", "qz", "pos_err", "rot_err", "body_dist"])
"""Columns of replay.csv, in order."""


# ----------------------------------------------------------------------------- helpers
def resample(desired: Trajectory, rate_hz: float) -> Trajectory:
    """The desired trajectory at ``rate_hz`` from its first to its last time, continuous quaternions."""
    if len(desired) < 2:
        raise InputError("desired trajectory needs at least 2 samples")
    dt = 1.0 / rate_hz
    n = int(np.floor(desired.duration / dt + 1e-9)) + 1
    t = desired.t[0] + dt * np.arange(n)
    out = desired.interpolate(t)
    out.q = quat.make_continuous(out.q)
    return out


def time_scaled(traj: Trajectory, scale: float) -> Trajectory:
    """Slow ``traj`` down by ``scale`` ≥ 1 about its start: t → t0 + s (t − t0), v, ω → v/s, ω/s."""
    t0 = traj.t[0]
    return Trajectory(t0 + scale * (traj.t - t0), traj.p.copy(), traj.q.copy(), traj.v / scale, traj.w / scale)


def clip_to_workspace(traj: Trajectory, arm: Arm, margin: float = 0.03, rotations: bool = False) -> tuple:
    """Move unreachable paddle positions into the arm's workspace.

    The wrist centre implied by each paddle pose (paddle origin + R · wrist offset) must lie in the
    shell ``r_min + margin ≤ |wrist − shoulder| ≤ r_max − margin`` around the shoulder (r_max = arm
    straight, r_min = elbow at its limit); outside it, the paddle is translated (orientation kept) so
    the wrist lands on the shell.

    Returns
    -------
    clipped : Trajectory
        Same times and orientations, positions moved where needed (table frame, m).
    mask : ndarray of bool, shape (N,)
        Samples that were moved.
    R : ndarray, shape (N, 3, 3)
        Only with ``rotations``: the paddle → table rotations of the orientations (``to_matrix``), for
        :meth:`~playback.robot.IKController.track`'s ``rotations``.
    """
    R = quat.to_matrix(traj.q)
    wrist = traj.p + R @ arm.wrist_offset
    rel = wrist - arm.shoulder
    dist = np.linalg.norm(rel, axis=1)
    r_min, r_max = arm.reach
    lo, hi = r_min + margin, r_max - margin
    target = np.clip(dist, lo, hi)
    mask = np.abs(target - dist) > 1e-12
    if np.array_equal(target, dist):        # nothing moves (the factor below is 0 everywhere)
        p = np.array(traj.p, dtype=float)
    else:
        p = traj.p + rel * (target / np.maximum(dist, 1e-9) - 1.0)[:, None]
    clipped = Trajectory(traj.t, p, traj.q, traj.v, traj.w)
    return (clipped, mask, R) if rotations else (clipped, mask)


def _ranges(times: np.ndarray, dt: float) -> str:
    """'0.100–0.250 s, 0.800 s' style summary of sample times."""
    if len(times) == 0:
        return ""
    parts, start, prev = [], times[0], times[0]
    for t in times[1:]:
        if t - prev > 1.5 * dt:
            parts.append((start, prev))
            start = t
        prev = t
    parts.append((start, prev))
    return ", ".join(f"{a:.3f} s" if b - a < 0.5 * dt else f"{a:.3f}–{b:.3f} s" for a, b in parts)


# ----------------------------------------------------------------------------- result
@dataclass
class Replay:
    """A replayed stroke.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Control-tick times (s) of the time-scaled desired trajectory.
    q : ndarray, shape (N, 7)
        Actual joint angles from the dynamics (rad), in ``info["joints"]`` order.
    q_cmd : ndarray, shape (N, 7)
        Commanded joint angles (rad).
    desired : Trajectory
        Time-scaled desired paddle pose at ``t`` (table frame), before workspace clipping.
    p : ndarray, shape (N, 3)
        Actual paddle position (table frame, m), pybullet link state.
    quat : ndarray, shape (N, 4)
        Actual paddle orientation ``[w,x,y,z]`` paddle → table.
    pos_err, rot_err : ndarray, shape (N,)
        |p − p_des| (m) and rotation angle between actual and desired (rad).
    body_dist : ndarray, shape (N,)
        Minimum arm–body distance (m; NaN where not computed: :func:`replay`'s ``body_distances``).
    time_scale : float
        s ≥ 1 applied to the input trajectory's time axis.
    weighting : str
    clipped_times : ndarray
        Times (s, scaled) whose targets were moved into the workspace.
    info : dict
        Arm model and calibration (:meth:`Arm.info`).
    metrics : dict
        Summary figures (see :func:`replay_metrics`).
    qd : ndarray, shape (N, 7) or None
        Actual joint velocities (rad/s).
    embodiment : dict
        What the embodiment mapping kept (:class:`~playback.robot.MappedStroke` ``report``), if used.
    feasible : bool or None
        The verdict of :func:`~playback.robot.verdict` (None when not judged), with its ``reasons``.
    """

    t: np.ndarray
    q: np.ndarray
    q_cmd: np.ndarray
    desired: Trajectory
    p: np.ndarray
    quat: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    body_dist: np.ndarray
    time_scale: float
    weighting: str
    clipped_times: np.ndarray
    info: dict
    metrics: dict = field(default_factory=dict)
    qd: np.ndarray | None = None
    embodiment: dict = field(default_factory=dict)
    feasible: bool | None = None
    reasons: list = field(default_factory=list)

    def to_frame(self) -> pd.DataFrame:
        """replay.csv as a DataFrame (:data:`REPLAY_COLUMNS`)."""
        data = np.column_stack([self.t, self.q, self.desired.p, self.desired.q, self.p, self.quat,
                                self.pos_err, self.rot_err, self.body_dist])
        return pd.DataFrame(data, columns=REPLAY_COLUMNS)

    def to_json(self) -> dict:
        """replay.json content."""
        return {**self.info, "weighting": self.weighting, "time_scale": self.time_scale,
                "rate_hz": float(round(1.0 / (self.t[1] - self.t[0]), 6)) if len(self.t) > 1 else None,
                "clipped_times": [round(float(t), 6) for t in self.clipped_times],
                "metrics": self.metrics, "feasible": self.feasible, "reasons": list(self.reasons),
                "embodiment": self.embodiment}

    def save(self, out_dir) -> tuple[Path, Path]:
        """Write ``replay.csv`` and ``replay.json`` into ``out_dir`` (atomically)."""
        out_dir = Path(out_dir)
        csv = write_csv(out_dir / "replay.csv", self.to_frame(), float_format="%.9g")
        js = write_text(out_dir / "replay.json", json.dumps(self.to_json(), indent=2) + "\n")
        return csv, js

    @classmethod
    def load(cls, out_dir) -> "Replay":
        """Read a saved replay (replay.csv + replay.json) back."""
        out_dir = Path(out_dir)
        csv, js = out_dir / "replay.csv", out_dir / "replay.json"
        for f in (csv, js):
            if not f.is_file():
                raise InputError("file not found", file=f)
        frame = pd.read_csv(csv)
        missing = [c for c in REPLAY_COLUMNS if c not in frame.columns]
        if missing:
            raise InputError("missing column", file=csv, field=missing[0])
        try:
            info = json.loads(js.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON ({exc.msg})", file=js) from None
        a = frame[REPLAY_COLUMNS].to_numpy(float)
        t = a[:, 0]
        des = Trajectory(t, a[:, 8:11], a[:, 11:15], np.zeros((len(t), 3)), np.zeros((len(t), 3)))
        keys = ("urdf", "base_position", "base_orientation", "paddle_link", "joints")
        return cls(t, a[:, 1:8], a[:, 1:8].copy(), des, a[:, 15:18], a[:, 18:22], a[:, 22], a[:, 23], a[:, 24],
                   float(info.get("time_scale", 1.0)), str(info.get("weighting", "")),
                   np.array(info.get("clipped_times", [])), {k: info[k] for k in keys if k in info},
                   info.get("metrics", {}), None, info.get("embodiment", {}), info.get("feasible"),
                   info.get("reasons", []))


def replay_metrics(arm: Arm, q: np.ndarray, qd: np.ndarray, pos_err, rot_err, body_dist) -> dict:
    """Summary of a replay: tracking RMSE, joint-limit and body-distance figures."""
    margin = arm.limit_margin(q)
    span = arm.upper - arm.lower
    return {
        "pos_rmse_m": float(np.sqrt(np.mean(pos_err**2))),
        "pos_max_m": float(np.max(pos_err)),
        "rot_rmse_deg": float(np.degrees(np.sqrt(np.mean(rot_err**2)))),
        "rot_max_deg": float(np.degrees(np.max(rot_err))),
        "joint_limit_violations": int(np.sum(margin < -1e-6)),
        "min_limit_margin_rad": float(np.min(margin)),
        "mean_limit_margin_rad": float(np.mean(np.min(margin, axis=1))),
        "mean_min_normalised_margin": float(np.mean(np.min(margin / span, axis=1))),
        "min_body_distance_m": float(np.min(body_dist)),
        "mean_body_distance_m": float(np.mean(body_dist)),
        "body_contacts": int(np.sum(body_dist <= 0.0)),
        "max_velocity_ratio": float(np.max(np.abs(qd) / arm.velocity_limits)),
    }


# ----------------------------------------------------------------------------- API
@dataclass
class KinematicPlan:
    """A time-scaled desired trajectory and the IK loop's commands along it.

    Attributes
    ----------
    scale : float
        Time scale s ≥ 1 applied to the desired trajectory.
    target : Trajectory
        The time-scaled desired paddle pose at the control rate (table frame), before clipping.
    clipped : ndarray of bool, shape (N,)
        Samples moved into the workspace (:func:`clip_to_workspace`).
    ik : IKResult
        The commanded joint trajectory.
    """

    scale: float
    target: Trajectory
    clipped: np.ndarray
    ik: IKResult


def plan_time_scale(base: Trajectory, arm: Arm, controller: IKController, rate_hz: float,
                    velocity_margin: float, max_time_scale: float, report, q_start=None) -> KinematicPlan:
    """The kinematic plan of :func:`replay`'s step 4: the least time scale whose commanded joint
    velocities stay below ``velocity_margin`` × the limits.

    The scale grows (at most 2× per attempt) until the plan's peak joint velocity is below the
    margin, then is bisected (geometrically) between the last failing and the passing scale; at
    most 10 attempts. With no passing scale up to ``max_time_scale``, the last attempt's plan.
    ``report(done, total)`` is called with 5–60 of 100 per attempt. ``q_start`` (7,): the start
    posture of the (clipped) first pose if already searched (:meth:`IKController.solve_pose`), else
    it is searched at each attempt.
    """
    scale, failing, best = 1.0, None, None
    for attempt in range(10):
        target = resample(time_scaled(base, scale), rate_hz) if scale != 1.0 else base
        clipped, mask, R = clip_to_workspace(target, arm, rotations=True)
        report(min(60, 5 + 6 * attempt), 100)
        ik = (controller.track(clipped, rotations=R) if q_start is None else
              controller.track(clipped, q_start, solve_start=False, rotations=R))
        peak = ik.peak_velocity_ratio
        plan = KinematicPlan(scale, target, mask, ik)
        if peak <= velocity_margin:
            best = plan
            if failing is None or scale / failing < 1.05:
                break
            scale = float(np.sqrt(scale * failing))
        else:
            failing = scale
            if best is not None:
                scale = float(np.sqrt(scale * best.scale))
            elif scale >= max_time_scale:
                break
            else:
                scale = min(max_time_scale, scale * min(2.0, peak / (0.95 * velocity_margin)))
    return best if best is not None else plan


def replay(desired: Trajectory, arm: Arm | None = None, weighting: str = "full", rate_hz: float = 200.0,
           progress=None, velocity_margin: float = 0.9, max_time_scale: float = 20.0,
           controller: IKController | None = None, dynamics_arm: Arm | None = None, q_start=None,
           dynamics_from: float | None = None, dynamics_lead: tuple = (40, 20),
           body_distances: bool = True) -> Replay:
    """Replay a desired paddle trajectory on the humanoid arm.

    Parameters
    ----------
    desired : Trajectory
        Paddle pose in the table frame (any sampling; resampled at ``rate_hz``).
    arm : Arm, optional
        Model and calibration (default :class:`Arm` ()); its pybullet client serves the IK queries,
        a clone runs the dynamics.
    weighting : {"full", "limits", "identity"}
        IK weighting (see :mod:`playback.robot._weighting`).
    rate_hz : float
        Control rate (Hz).
    progress : callable, optional
        ``progress(done, total)`` (the project's callback convention), called with ``total = 100``:
        0–60 while the time scale is searched, 70 before the dynamics, 100 at the end.
    velocity_margin : float
        Joint velocities of the kinematic plan must stay below this fraction of the limits; the
        trajectory is slowed down until they do.
    max_time_scale : float
        Refuse to slow down more than this (then the velocity-limited plan is used as it is).
    controller : IKController, optional
        The IK controller (default: a new one with ``weighting``).
    dynamics_arm : Arm, optional
        A clone of ``arm`` (:meth:`~playback.robot.Arm.clone`) whose pybullet client runs the
        dynamics, for reuse across replays (its simulation is reset first, so the result is that
        of a fresh clone); default: a fresh clone, closed afterwards.
    q_start : ndarray, shape (7,), optional
        The start posture of ``desired``'s first pose (clipped to the workspace) if it has been
        searched already (:meth:`IKController.solve_pose` from the default seed), used when the
        resampled trajectory starts at exactly that pose (then the search would give it); otherwise,
        and by default, searched.
    dynamics_from : float, optional
        Only the states from this time (s) on need be the dynamics of the whole replay: the dynamics
        is started shortly before it where that is seen to give the same states
        (:func:`~playback.robot.windowed_dynamics`), the ticks before are the commanded ones
        (``metrics["dynamics_from_tick"]`` says from which tick the states are simulated).
    dynamics_lead : (int, int)
        With ``dynamics_from``: the ticks before it that the dynamics and its check run start
        (``lead`` and ``check`` of :func:`~playback.robot.windowed_dynamics`).
    body_distances : bool
        Compute the arm–body distance of every state (default); False leaves ``body_dist`` NaN and
        the body figures of the metrics NaN / 0, for callers that read none of them (the rally:
        ~35 µs per tick).

    Returns
    -------
    Replay
    """
    report = progress or (lambda done, total: None)
    arm = arm if arm is not None else Arm()
    controller = controller or IKController(arm, weighting=weighting)
    dt = 1.0 / rate_hz
    base = resample(desired, rate_hz)
    if q_start is not None and not (np.array_equal(base.p[0], desired.p[0]) and np.array_equal(base.q[0], desired.q[0])):
        q_start = None                  # the resampling moved the first pose (by rounding): search
    plan = plan_time_scale(base, arm, controller, rate_hz, velocity_margin, max_time_scale, report, q_start)
    scale, target, mask, ik = plan.scale, plan.target, plan.clipped, plan.ik
    if mask.any():
        warnings.warn(f"{int(mask.sum())} unreachable targets clipped to the workspace at "
                      f"{_ranges(target.t[mask], dt)}", stacklevel=2)
    report(70, 100)
    sim = dynamics_arm if dynamics_arm is not None else arm.clone()
    try:
        if dynamics_from is None:
            q_act, qd_act, p_paddle, quat_paddle, body_dist = simulate_dynamics(sim, ik.q, ik.qdot, dt,
                                                                                distances=body_distances)
            first = 0
        else:
            needed = int(np.searchsorted(target.t, dynamics_from - 1e-9))
            q_act, qd_act, p_paddle, quat_paddle, body_dist, first = windowed_dynamics(
                sim, ik.q, ik.qdot, dt, needed, ik.p, quat.from_matrix(ik.R), *dynamics_lead,
                distances=body_distances)
    finally:
        if dynamics_arm is None:
            sim.close()
    quat_paddle = quat.make_continuous(quat_paddle)
    pos_err = np.linalg.norm(p_paddle - target.p, axis=1)
    rot_err = quat.angle_between(quat_paddle, target.q)
    metrics = replay_metrics(arm, q_act, qd_act, pos_err, rot_err, body_dist)
    metrics.update({"time_scale": scale, "ik_us_per_step": ik.step_us, "ik_us_per_step_wall": ik.step_us_wall,
                    "network_iterations_per_step": ik.network_iterations,
                    "ik_velocity_limited_steps": ik.velocity_limited,
                    "clipped_samples": int(mask.sum()), "dynamics_from_tick": first,
                    "cmd_min_limit_margin_rad": float(np.min(arm.limit_margin(ik.q))),
                    "cmd_min_body_distance_m": float(np.nanmin(ik.body_distance))
                    if np.isfinite(ik.body_distance).any() else None})
    report(100, 100)
    return Replay(target.t, q_act, ik.q, target, p_paddle, quat_paddle, pos_err, rot_err, body_dist, scale,
                  weighting, target.t[mask], {**arm.info(), "weighting": weighting}, metrics, qd_act)


def synthetic_stroke(arm: Arm | None = None, duration: float = 1.0, rate_hz: float = 200.0,
                     amplitude: float = 0.5, seed: int = 0) -> Trajectory:
    """A smooth backhand-like paddle path near the hitting area, reachable by construction.

    The forward kinematics of a minimum-jerk joint-space swing from a back-swing to a follow-through
    configuration (perturbed by ``seed``); used by tests and benchmarks before human strokes exist.
    ``amplitude`` (rad) scales the swing. Table frame, times from 0.
    """
    arm = arm if arm is not None else Arm()
    rng = np.random.default_rng(seed)
    hit = np.array([0.3, 0.5, 0.8, 1.7, -0.6, 0.3, 0.0]) + rng.normal(0, 0.05, 7)
    swing = np.array([-0.6, 0.4, -0.8, 0.6, -0.9, 0.6, 0.3]) * amplitude
    t = np.arange(int(round(duration * rate_hz)) + 1) / rate_hz
    s = t / duration
    blend = smoothstep(s, 0.0, 1.0)
    Q = np.clip(hit - swing / 2 + blend[:, None] * swing[None, :], arm.lower + 0.05, arm.upper - 0.05)
    P = np.empty((len(t), 3))
    R = np.empty((len(t), 3, 3))
    for i, q in enumerate(Q):
        P[i], R[i] = arm.fk_matrix(q)
    return Trajectory.from_poses(t, P, quat.from_matrix(R))


def desired_from_patterns(patternset, pattern: int | None = None, hit=None, at: float | None = None,
                          rate_hz: float = 200.0) -> Trajectory:
    """The desired paddle trajectory for a replay from a :class:`patterns.patternset.PatternSet`.

    ``pattern`` picks ``patternset.patterns[pattern]``; ``hit`` (3,) m synthesises a stroke for that
    hitting point (``at`` = stroke-relative hitting time, s); neither = the representative pattern.
    With both, the chosen pattern is retargeted to hit ``hit`` (at ``at``). The selection is
    :func:`patterns.export.select_pattern`'s, so a replay and an export of the same arguments agree.
    """
    return servo_trajectory(select_pattern(patternset, pattern, hit, at), rate_hz)
