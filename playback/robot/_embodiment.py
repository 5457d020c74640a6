"""The embodiment mapping: a human's stroke pattern → a stroke the arm can play (reach, body, limits,
timing). Private to :mod:`playback.robot`; :class:`EmbodimentMap` is the public name.

Design (docs/players.md says why): a pattern is mapped in four steps, each keeping the stroke's
shape as far as the arm allows, and reports what it kept.

1. **Side**: the arm plays every stroke on its own backhand side. A left-hander's backhand and a
   right-hander's forehand are mirrored in the table's x–z plane
   (:func:`mocap.sim.mirror_quaternion`: ``p → M p``, ``R → M R N``); a forehand's blade is also
   turned over about its handle axis (:func:`flip_blade`), because within the URDF's joint ranges
   no forehand grip posture on the arm's right side is clear of its body. Hand and style are
   estimated from the patterns (:func:`stroke_side`) unless given.
2. **Hitting area**: the stroke is translated rigidly so the centre of the human's hitting area
   (the mean demonstrated hitting point) moves into the robot's (:data:`ROBOT_HITTING_AREA`, a
   ball of ``area_radius`` around the point the robot's base was calibrated for: a human already
   inside it is left where it is).
3. **Workspace**: if a sample's wrist centre leaves the arm's reach shell, or the paddle or the
   wrist comes nearer than ``body_margin`` to the robot's body (its URDF collision shapes), the
   stroke is scaled about its hitting point (positions and rotation vectors about the hitting
   pose, :func:`transform_pattern`) by the largest amplitude ≤ 1 that is inside: one similarity,
   no sample is clipped.
4. **Timing** (:meth:`EmbodimentMap.retime`): the path's joint trajectory (closed-loop IK along
   the path, at a time scale where no velocity limit binds; start posture in :meth:`joint_path`)
   is re-parameterised by
   :func:`playback.robot._retiming.speed_profile` under the URDF velocity limits (× a margin) and
   acceleration limits (:func:`acceleration_limits`), never faster than demonstrated.

Frames: table frame throughout; quaternions ``[w, x, y, z]`` paddle → table.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mocap.base import Trajectory
from mocap.base import rotations as quat
from mocap.sim import mirror_quaternion
from patterns.pattern import StrokePattern, from_rotvec

from ._arm import Arm
from ._ik import READY_POSE, IKController
from ._retiming import retimed_times, speed_profile

MIRROR = np.array([1.0, -1.0, 1.0])
"""The table-frame mirror y → −y as a diagonal."""

IK_TOLERANCE = 0.01
"""Largest distance (m) between the retiming's joint path and the stroke it should follow."""
BODY_TOLERANCE = 0.02
"""Least arm–body distance (m, pybullet's closest points of all arm links) along the joint path."""

ROBOT_HITTING_AREA = (-0.30, 0.15, 0.25)
"""Centre of the robot's hitting area (m, table frame) for the default base pose
(:data:`~playback.robot.DEFAULT_BASE_POSITION`): where the base was calibrated for, on the arm's
backhand side (every stroke is played there, a forehand mirrored and its blade turned over)."""


def transform_pattern(pattern, rotation: np.ndarray, amplitude: float):
    """The pattern rotated rigidly about its hitting point and scaled in amplitude about it.

    Positions ``p' = p_h + a R (p - p_h)``, velocities and accelerations ``a R v``, ``a R acc``;
    orientations ``q' = exp(a R log(q q_h*)) R q_h`` with angular rates ``a R w`` (exact for the
    hit, first-order away from it). Times are unchanged.

    Parameters
    ----------
    pattern : patterns.pattern.StrokePattern
    rotation : ndarray, shape (4,)
        ``R`` as a quaternion, table frame.
    amplitude : float
        ``a`` > 0.
    """
    h = pattern.hit_knot
    ph, qh = pattern.knot_positions[h], pattern.knot_quaternions[h]
    rel = pattern.knot_rotvecs()                    # log(q ⊗ q_h*), kept by the pattern
    # the six knot arrays rotated in one call (elementwise: the numbers of one call each)
    moved = quat.rotate(rotation, np.stack([pattern.knot_positions - ph, rel, pattern.knot_velocities,
                                            pattern.knot_accelerations, pattern.knot_angular_velocities,
                                            pattern.knot_angular_accelerations]))
    p = ph + amplitude * moved[0]
    rel = amplitude * moved[1]
    q = from_rotvec(rel, quat.multiply(rotation, qh))      # exp(a R log(q q_h*)) ⊗ R q_h (unit)
    v, a, w, alpha = (amplitude * x for x in moved[2:])
    out = StrokePattern(pattern.knot_times, p, q, v, a, w, alpha, h, t0=0.0,
                        source=(pattern.source + " transformed").strip())
    out.keep_rotvecs(rel)           # log(q' ⊗ q'_h*) = a R log(q q_h*), to rounding
    return out


def mirror_pattern(pattern: StrokePattern) -> StrokePattern:
    """The pattern's mirror image in the table's x–z plane (exact: the knots' images)."""
    return StrokePattern(pattern.knot_times, pattern.knot_positions * MIRROR,
                         mirror_quaternion(pattern.knot_quaternions), pattern.knot_velocities * MIRROR,
                         pattern.knot_accelerations * MIRROR, -pattern.knot_angular_velocities * MIRROR,
                         -pattern.knot_angular_accelerations * MIRROR, pattern.hit_knot, pattern.t0,
                         (pattern.source + " mirrored").strip())


BLADE_FLIP = np.array([0.0, 0.0, 1.0, 0.0])
"""The paddle turned over about its own handle → tip axis (y): 180°, ``R → R diag(−1, 1, −1)``."""


def flip_blade(pattern: StrokePattern) -> StrokePattern:
    """The pattern with the blade turned over about its handle → tip axis (exact: ``q → q ⊗ [0, 0, 1, 0]``;
    positions, velocities and the table-frame angular rates are unchanged), so the other face hits."""
    return StrokePattern(pattern.knot_times, pattern.knot_positions,
                         quat.multiply(pattern.knot_quaternions, BLADE_FLIP), pattern.knot_velocities,
                         pattern.knot_accelerations, pattern.knot_angular_velocities,
                         pattern.knot_angular_accelerations, pattern.hit_knot, pattern.t0,
                         (pattern.source + " flipped").strip())


def translate_pattern(pattern: StrokePattern, shift) -> StrokePattern:
    """The pattern moved rigidly by ``shift`` (3,) m (table frame)."""
    return StrokePattern(pattern.knot_times, pattern.knot_positions + np.asarray(shift, float),
                         pattern.knot_quaternions, pattern.knot_velocities, pattern.knot_accelerations,
                         pattern.knot_angular_velocities, pattern.knot_angular_accelerations, pattern.hit_knot,
                         pattern.t0, pattern.source)


def stroke_side(patterns) -> tuple[str, str]:
    """``(style, hand)`` of demonstrated patterns: a forehand hits with the paddle's +z face
    towards the opponent (+x), a backhand with −z; a right-hander's backhand sweeps towards −y at
    the hit and a forehand towards +y (a left-hander's the other way)."""
    face_x, vy = [], []
    for p in patterns:
        tr = p.evaluate(np.array([p.hit_time]))
        face_x.append(quat.rotate(tr.q[0], np.array([0.0, 0.0, 1.0]))[0])
        vy.append(tr.v[0, 1])
    style = "forehand" if np.median(face_x) > 0 else "backhand"
    right = np.median(vy) < 0 if style == "backhand" else np.median(vy) > 0
    return style, "right" if right else "left"


def _box_distance(local, half):
    d = np.abs(local) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)


def body_shapes(arm: Arm) -> list:
    """The robot body's collision shapes from pybullet: ``(kind, centre (3,), R (3, 3), dims)``."""
    pb, c = arm.pybullet, arm.client
    shapes = []
    for link in arm.body_link_indices:
        if link == -1:
            pos, orn = pb.getBasePositionAndOrientation(arm.body, physicsClientId=c)
        else:
            s = pb.getLinkState(arm.body, link, computeForwardKinematics=True, physicsClientId=c)
            pos, orn = s[0], s[1]
        R_link = quat.to_matrix(np.array(orn)[[3, 0, 1, 2]])
        for d in pb.getCollisionShapeData(arm.body, link, physicsClientId=c):
            kind, dims, lpos, lorn = d[2], np.array(d[3]), np.array(d[5]), np.array(d[6])
            R = R_link @ quat.to_matrix(lorn[[3, 0, 1, 2]])
            shapes.append((kind, np.array(pos) + R_link @ lpos, R, dims))
    return shapes


def body_clearance(arm: Arm, points: np.ndarray, shapes=None) -> np.ndarray:
    """Signed distance (N,) m of table-frame points (N, 3) to the robot's body (negative inside)."""
    pb = arm.pybullet
    shapes = body_shapes(arm) if shapes is None else shapes
    out = np.full(len(points), np.inf)
    for kind, centre, R, dims in shapes:
        local = (points - centre) @ R
        if kind == pb.GEOM_BOX:
            d = _box_distance(local, dims / 2)
        elif kind == pb.GEOM_SPHERE:
            d = np.linalg.norm(local, axis=1) - dims[0]
        elif kind in (pb.GEOM_CYLINDER, pb.GEOM_CAPSULE):
            radial = np.linalg.norm(local[:, :2], axis=1)
            d = _box_distance(np.column_stack([radial, np.abs(local[:, 2])]), np.array([dims[1], dims[0] / 2]))
        else:
            continue
        out = np.minimum(out, d)
    return out


def acceleration_limits(arm: Arm, q=READY_POSE, headroom: float = 0.5) -> np.ndarray:
    """Joint acceleration limits (7,) rad/s²: ``headroom`` × URDF effort / the joint's own inertia
    (diagonal of pybullet's mass matrix at ``q``), so the rest of the effort holds gravity and the
    coupling to the other joints (the URDF itself gives no acceleration limits)."""
    pb, c = arm.pybullet, arm.client
    effort = np.array([pb.getJointInfo(arm.body, j, physicsClientId=c)[10] for j in arm.joint_indices])
    M = np.array(pb.calculateMassMatrix(arm.body, [float(a) for a in q], physicsClientId=c))
    return headroom * effort / np.diag(M)[:7]


@dataclass
class MappedStroke:
    """A human pattern mapped onto the arm.

    Attributes
    ----------
    pattern : StrokePattern
        Mirrored, re-anchored and scaled pattern, demonstrated timing (table frame).
    trajectory : Trajectory or None
        The retimed paddle trajectory at the control rate (after :meth:`EmbodimentMap.retime`).
    joints : ndarray, shape (N, 7) or None
        The joint path of the retiming at the trajectory's times (rad).
    report : dict
        ``mirrored, shift_m, amplitude, shape_deviation_m, shape_deviation_deg, hit_speed_demonstrated,
        hit_speed, hit_speed_kept, time_scale, hit_time, map_ms`` and the feasibility ``reasons``.
    """

    pattern: StrokePattern
    trajectory: Trajectory | None = None
    joints: np.ndarray | None = None
    report: dict = field(default_factory=dict)


class EmbodimentMap:
    """Human stroke patterns → strokes inside the arm's reach, body clearance, limits and timing.

    Parameters
    ----------
    arm : Arm
    hand : {"right", "left"}
        The human's playing hand.
    style : {"backhand", "forehand"}
    human_area : array_like (3,)
        Centre of the human's hitting area (m, table frame, the human's side).
    area_radius : float
        Radius of the robot's hitting area (m): a human centre within it is not moved.
    robot_area : array_like (3,), optional
        Centre of the robot's hitting area (m, table frame); default :data:`ROBOT_HITTING_AREA`
        (the rally passes where its balls come).
    reach_margin, body_margin : float
        Wrist-shell margin (m, as :func:`~playback.robot.clip_to_workspace`) and least paddle /
        wrist distance to the body (m).
    velocity_margin : float
        Fraction of the URDF velocity limits the retimed joint path may use.
    """

    def __init__(self, arm: Arm, hand: str = "right", style: str = "backhand", human_area=None,
                 area_radius: float = 0.05, reach_margin: float = 0.03, body_margin: float = 0.06,
                 velocity_margin: float = 0.8, min_amplitude: float = 0.4, robot_area=None):
        if hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', got {hand!r}")
        if style not in ("backhand", "forehand"):
            raise ValueError(f"style must be 'backhand' or 'forehand', got {style!r}")
        self.arm, self.hand, self.style = arm, hand, style
        # a right-hander's backhand is the arm's own stroke; a left hand or a forehand puts the
        # stroke on the other side of the body: mirrored (both: twice, i.e. not at all)
        self.mirrored = (hand == "left") != (style == "forehand")
        self.flipped = style == "forehand"
        self.robot_area = np.array(ROBOT_HITTING_AREA if robot_area is None else robot_area, float)
        centre = np.asarray(human_area, float) * (MIRROR if self.mirrored else 1.0) if human_area is not None \
            else self.robot_area
        offset = self.robot_area - centre
        dist = float(np.linalg.norm(offset))
        self.shift = offset * max(0.0, 1.0 - area_radius / dist) if dist > 0 else np.zeros(3)
        self.reach_margin, self.body_margin = reach_margin, body_margin
        self.velocity_margin, self.min_amplitude = velocity_margin, min_amplitude
        self._shapes = body_shapes(arm)
        # constants of the arm's kinematics (each a forward-kinematics pass)
        self._wrist_offset, self._shoulder, self._reach_range = arm.wrist_offset, arm.shoulder, arm.reach
        self.v_max = arm.velocity_limits * velocity_margin
        self.a_max = acceleration_limits(arm)
        self._controller = self._reach = self._seed = None

    @classmethod
    def for_patterns(cls, patternset, arm: Arm, hand: str | None = None, **kwargs) -> "EmbodimentMap":
        """The map of a PatternSet's (or a list of patterns') player: style and hand estimated
        (:func:`stroke_side`), the human area the mean demonstrated hitting point."""
        pats = list(getattr(patternset, "patterns", patternset))
        style, estimated = stroke_side(pats)
        hits = np.array([p.knot_positions[p.hit_knot] for p in pats])
        return cls(arm, hand or estimated, style, hits.mean(axis=0), **kwargs)

    # ---------------------------------------------------------------- geometry
    def to_robot(self, point) -> np.ndarray:
        """A human-side table-frame point (3,) in the robot's frame of the stroke (mirror, shift)."""
        p = np.asarray(point, float)
        return (p * MIRROR if self.mirrored else p) + self.shift

    def to_human(self, point) -> np.ndarray:
        """Inverse of :meth:`to_robot`."""
        p = np.asarray(point, float) - self.shift
        return p * MIRROR if self.mirrored else p

    def violation(self, traj: Trajectory) -> np.ndarray:
        """How far (m, ≥ 0) each sample is outside the reach shell or inside the body margin."""
        R = quat.to_matrix(traj.q)
        wrist = traj.p + R @ self._wrist_offset
        dist = np.linalg.norm(wrist - self._shoulder, axis=1)
        r_min, r_max = self._reach_range
        reach = np.maximum(np.maximum(r_min + self.reach_margin - dist, dist - (r_max - self.reach_margin)), 0.0)
        clear = body_clearance(self.arm, np.vstack([traj.p, wrist]), self._shapes)
        body = np.maximum(self.body_margin - clear, 0.0).reshape(2, -1).max(axis=0)
        return np.maximum(reach, body)

    def fit(self, pattern: StrokePattern, rate_hz: float = 50.0, max_amplitude: float = 1.0):
        """The largest scaling about the hit (amplitude in [min_amplitude, max_amplitude]) inside the
        workspace; the pattern itself when it already is inside.

        The bisection (10 steps) scales the pattern's samples at ``rate_hz`` (positions exactly,
        rotations as :func:`transform_pattern` does at the knots), so the pattern is evaluated once;
        the scaled pattern is then evaluated and, should it still leave the workspace between the
        knots, scaled by a further 0.98 (at most 5 times).

        Returns
        -------
        fitted : StrokePattern
        amplitude : float
        samples : (Trajectory, Trajectory)
            The pattern's and the fitted pattern's samples at ``rate_hz`` (times from 0, s).
        """
        t = np.arange(0.0, pattern.duration, 1.0 / rate_hz)
        tr = pattern.evaluate(t)
        h = pattern.hit_knot
        ph, qh = pattern.knot_positions[h], pattern.knot_quaternions[h]
        rel = quat.log(quat.multiply(tr.q, quat.conjugate(qh)))

        def scaled(a):
            return Trajectory(t, ph + a * (tr.p - ph), quat.multiply(quat.exp(a * rel), qh), a * tr.v, a * tr.w)

        def inside(a):
            return not self.violation(tr if a == 1.0 else scaled(a)).any()

        if inside(max_amplitude):
            amplitude = max_amplitude
        elif not inside(self.min_amplitude):
            amplitude = self.min_amplitude
        else:
            lo, hi = self.min_amplitude, max_amplitude
            for _ in range(10):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if inside(mid) else (lo, mid)
            amplitude = lo
        if amplitude == 1.0:
            return pattern, 1.0, (tr, tr)
        for _ in range(5):
            fitted = transform_pattern(pattern, np.array([1.0, 0.0, 0.0, 0.0]), amplitude)
            out = fitted.evaluate(t)
            if amplitude <= self.min_amplitude or not self.violation(out).any():
                break
            amplitude = max(self.min_amplitude, 0.98 * amplitude)
        return fitted, amplitude, (tr, out)

    def map_geometry(self, pattern: StrokePattern, max_amplitude: float = 1.0) -> MappedStroke:
        """Steps 1–3: mirror, re-anchor, fit (amplitude at most ``max_amplitude``); the report says
        what was kept (the shape deviation: RMS over 50 Hz samples of the hit-relative positions and
        rotations, fitted against the mirrored and re-anchored pattern)."""
        c0 = time.perf_counter()
        moved = mirror_pattern(pattern) if self.mirrored else pattern
        moved = flip_blade(moved) if self.flipped else moved
        if np.any(self.shift != 0):
            moved = translate_pattern(moved, self.shift)
        fitted, amplitude, (a, b) = self.fit(moved, max_amplitude=max_amplitude)
        ha, hb = moved.hit_knot, fitted.hit_knot
        dev_p = (b.p - fitted.knot_positions[hb]) - (a.p - moved.knot_positions[ha])
        ra = quat.log(quat.multiply(a.q, quat.conjugate(moved.knot_quaternions[ha])))
        rb = quat.log(quat.multiply(b.q, quat.conjugate(fitted.knot_quaternions[hb])))
        remaining = self.violation(b)
        report = {"hand": self.hand, "style": self.style, "mirrored": self.mirrored, "blade_flipped": self.flipped,
                  "shift_m": self.shift.tolist(), "amplitude": amplitude,
                  "shape_deviation_m": float(np.sqrt(np.mean(np.sum(dev_p ** 2, axis=1)))),
                  "shape_deviation_deg": float(np.degrees(np.sqrt(np.mean(np.sum((rb - ra) ** 2, axis=1))))),
                  "outside_workspace_m": float(remaining.max()), "reasons": []}
        if remaining.max() > 0:
            report["reasons"].append(f"unreachable: {remaining.max() * 1000:.0f} mm outside the workspace "
                                     f"at the smallest amplitude {amplitude:.2f}")
        report["map_ms"] = (time.perf_counter() - c0) * 1000
        return MappedStroke(fitted, report=report)

    # ---------------------------------------------------------------- timing
    def joint_path(self, pattern: StrokePattern, rate_hz: float = 100.0, search: bool = False, seed=None):
        """Path times ``s`` (N,), joint path ``q(s)`` (N, 7) and its IK position error (N,) m:
        the IK loop along the path slowed 20× (no velocity limit binds), sampled at ``rate_hz``.

        The start posture: the full search of :meth:`~playback.robot.IKController.solve_pose`
        (joint limits and body) for the map's first stroke or with ``search``; otherwise damped
        least squares from the last searched posture (a few ms instead of some 50: a player's
        strokes start near each other, and :meth:`map` searches again if the path fails); ``seed``
        (7,) replaces that posture as the least-squares seed (:meth:`map`'s retries start from the
        attempt before, whose start pose is nearer)."""
        if self._controller is None:
            # joint-limit weighting: a smooth path (the body term, queried every few steps, adds kinks)
            self._controller = IKController(self.arm, weighting="limits")
            self._reach = IKController(self.arm, weighting="identity")
        tr = pattern.sample(rate_hz)
        slow = Trajectory(tr.t * 20.0, tr.p, tr.q, tr.v / 20.0, tr.w / 20.0)
        R0 = quat.to_matrix(tr.q[0])
        if search or self._seed is None:
            q0 = self._seed = self._controller.solve_pose(tr.p[0], R0)
        else:
            q0 = self._reach.solve_pose(tr.p[0], R0, self._seed if seed is None else seed)
        ik = self._controller.track(slow, q0, solve_start=False)
        return tr.t, ik.q, np.linalg.norm(ik.p - tr.p, axis=1)

    def path_check(self, pattern: StrokePattern, path_rate_hz: float = 100.0, search: bool = False, seed=None):
        """The joint path of a pattern (:meth:`joint_path`) and its two checks: ``(s, q, ik_err,
        clearance)``, ``clearance`` the least arm–body distance along it (m, :meth:`_path_clearance`)."""
        s, q, ik_err = self.joint_path(pattern, path_rate_hz, search, seed)
        return s, q, ik_err, self._path_clearance(q)

    def retime(self, mapped: MappedStroke, rate_hz: float = 200.0, path_rate_hz: float = 100.0,
               search: bool = False, seed=None, path=None) -> MappedStroke:
        """Step 4: the retimed trajectory at ``rate_hz``; adds hit speed and time scale to the report
        (``search``, ``seed``: the start posture, :meth:`joint_path`; ``path``: the pattern's
        :meth:`path_check` when already made)."""
        c0 = time.perf_counter()
        pat = mapped.pattern
        s, q, ik_err, clearance = path if path is not None else self.path_check(pat, path_rate_hz, search, seed)
        ds = s[1] - s[0]
        dq = np.gradient(q, ds, axis=0)
        ddq = np.gradient(dq, ds, axis=0)
        x = speed_profile(dq, ddq, ds, self.v_max, self.a_max, cap=1.0)
        t_new = retimed_times(x, ds)
        n = int(np.floor(t_new[-1] * rate_hz + 1e-9)) + 1
        t_out = np.arange(n) / rate_hz
        s_out = np.interp(t_out, t_new, s)
        sdot = np.interp(t_out, t_new, np.sqrt(x))
        tr = pat.evaluate(s_out)
        traj = Trajectory(t_out, tr.p, tr.q, tr.v * sdot[:, None], tr.w * sdot[:, None])
        hit_time = float(np.interp(pat.hit_time, s, t_new))
        demo = float(np.linalg.norm(pat.evaluate(np.array([pat.hit_time])).v[0]))
        sdot_hit = float(np.sqrt(np.interp(pat.hit_time, s, x)))
        report = dict(mapped.report)
        report.update({"hit_speed_demonstrated": demo, "hit_speed": demo * sdot_hit, "hit_speed_kept": sdot_hit,
                       "time_scale": float(t_new[-1] / s[-1]), "hit_time": hit_time,
                       "demonstrated_hit_time": float(pat.hit_time),
                       "path_ik_error_max_m": float(ik_err.max()), "path_body_distance_m": float(clearance),
                       "retime_ms": (time.perf_counter() - c0) * 1000})
        report["reasons"] = list(mapped.report.get("reasons", []))
        if ik_err.max() > IK_TOLERANCE:
            report["reasons"].append(f"limits: the joint path misses the stroke by up to {ik_err.max() * 1000:.0f} mm "
                                     "(joint position limits)")
        if clearance < BODY_TOLERANCE:
            report["reasons"].append(f"contact: the arm comes within {clearance * 1000:.0f} mm of the body")
        return MappedStroke(pat, traj, np.array([np.interp(t_out, t_new, qi) for qi in q.T]).T, report)

    def _path_clearance(self, q: np.ndarray, step: int = 2, coarse: int = 8) -> float:
        """Least arm–body distance (m, at most 0.1) over every ``step``-th posture of a joint path
        (N, 7); the postures every ``coarse`` first, and when they already come nearer than
        :data:`BODY_TOLERANCE` (the path fails) their distance, an upper bound of the least."""
        dist = lambda qs: min(self.arm.body_distance(qk, max_distance=0.1) for qk in qs)
        first = dist(q[::coarse])
        if first < BODY_TOLERANCE:
            return first
        rest = [qk for i, qk in enumerate(q) if i % step == 0 and i % coarse != 0]
        return min(first, dist(rest)) if rest else first

    def map(self, pattern: StrokePattern, rate_hz: float = 200.0, attempts: int = 3) -> MappedStroke:
        """All four steps (:meth:`map_geometry`, :meth:`retime`). Where the joint path cannot follow
        the stroke (a joint at its position limit: IK error above :data:`IK_TOLERANCE`) or an arm
        link comes nearer the body than :data:`BODY_TOLERANCE`, the stroke is scaled down by 0.85
        and mapped again, at most ``attempts`` more times; if the last attempt fails too, its start
        posture is searched afresh (:meth:`joint_path`)."""
        def ok(path):
            return path[2].max() <= IK_TOLERANCE and path[3] >= BODY_TOLERANCE

        # the retries check the joint path only; the retiming runs once, on the last attempt
        geom = self.map_geometry(pattern)
        path = self.path_check(geom.pattern)
        for _ in range(attempts):
            amplitude = geom.report["amplitude"]
            if ok(path) or amplitude <= self.min_amplitude:
                break
            geom = self.map_geometry(pattern, max(self.min_amplitude, 0.85 * amplitude))
            # a retry after a body contact starts from the attempt's start posture, after a joint
            # limit from the searched one
            path = self.path_check(geom.pattern, seed=path[1][0] if path[2].max() <= IK_TOLERANCE else None)
        if not ok(path):
            path = self.path_check(geom.pattern, search=True)
        return self.retime(geom, rate_hz, path=path)
