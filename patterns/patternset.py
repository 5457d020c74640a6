"""PatternSet: the result of learning from a StrokeSet, and its patterns.json file.

``learn(strokes)`` runs the whole stage: hit alignment → StrokePCA → curvature compaction (the
candidate knot points) → knot selection from the PCA → one StrokePattern per demonstrated stroke,
plus the maps that synthesise a pattern for an unseen hitting point. See docs/patterns-format.md.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from mocap.base import write_text
from mocap.base import InputError
from mocap.io import read_json_object
from segment.strokes import StrokeSet

from .compaction import compact_strokes
from .generalize import METHODS, ScorePredictor, check_hit
from .knots import curve_derivatives, pca_knots
from .pattern import SPLINE_TYPE, StrokePattern, to_rotvec
from .pca import ANGLE_SCALE, StrokePCA, align_strokes, check_strokes

FORMAT = "strokelab-patterns"
VERSION = 1
UNITS = {"time": "s", "length": "m", "angle": "rad", "velocity": "m/s", "angular_velocity": "rad/s"}
FRAME = "world (table) frame; quaternions [w, x, y, z] rotate paddle -> world"


def grid_times(hit_index: int, n_points: int, pre: float, post: float) -> np.ndarray:
    """Stroke-relative times (n,) of the phase grid for given pre-/post-hit durations (s)."""
    u_pre = np.linspace(0.0, 1.0, hit_index + 1)
    u_post = np.linspace(0.0, 1.0, n_points - hit_index)[1:]
    return np.concatenate([pre * u_pre, pre + post * u_post])


@dataclass
class PatternSet:
    """Learned stroke patterns.

    Attributes
    ----------
    pca : StrokePCA
        PCA of the hit-aligned strokes (features ``[p (m), r (rad)]`` relative to ``q_ref``).
    hit_index : int
        Phase-grid index of the hit.
    q_ref : ndarray, shape (4,)
        Reference orientation of the rotation-vector features.
    knot_indices : ndarray of int, shape (K,)
        Phase-grid indices of the knots (start, hit and end included).
    patterns : list of StrokePattern
        One per demonstrated stroke, in StrokeSet order.
    segment_ids : ndarray of int, shape (k,)
    hit_positions : ndarray, shape (k, 3)
        Demonstrated hitting positions (m, world frame).
    durations : ndarray, shape (k, 2)
        ``[start → hit, hit → end]`` durations (s).
    hit_velocities : ndarray, shape (k, 3)
        Demonstrated paddle velocities at the hit (m/s, world frame).
    info : dict
        Learning parameters and figures (compaction ratio, knot rule, ...).
    """

    pca: StrokePCA
    hit_index: int
    q_ref: np.ndarray
    knot_indices: np.ndarray
    patterns: list
    segment_ids: np.ndarray
    hit_positions: np.ndarray
    durations: np.ndarray
    hit_velocities: np.ndarray
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self._predictors = {}

    def __len__(self) -> int:
        return len(self.patterns)

    @property
    def n_points(self) -> int:
        return self.pca.mean_.shape[0]

    @property
    def mean_times(self) -> np.ndarray:
        """Phase-grid times (n,) of the mean stroke (s)."""
        pre, post = self.durations.mean(axis=0)
        return grid_times(self.hit_index, self.n_points, pre, post)

    # ------------------------------------------------------------------ patterns from features
    def pattern_from_features(self, features: np.ndarray, times: np.ndarray, source: str = "",
                              rates=None, accelerations=None) -> StrokePattern:
        """A pattern through the knot points of aligned features (n, 6) at times (n,).

        Feature derivatives (n, 6) default to those of a cubic spline through the features.
        """
        if rates is None or accelerations is None:
            rates, accelerations = curve_derivatives(times, features)
        return StrokePattern.from_features(times, features, rates, accelerations, self.q_ref, self.knot_indices,
                                           self.hit_index, t0=0.0, source=source)

    def fit_stroke(self, strokes: StrokeSet, i: int) -> StrokePattern:
        """The pattern of stroke ``i`` of any StrokeSet on this model's grid and knots."""
        a = align_strokes(strokes.subset([i]), n_points=self.n_points, q_ref=self.q_ref, hit_index=self.hit_index)
        return self.aligned_pattern(a, 0, int(strokes.segment_ids[i]))

    def aligned_pattern(self, aligned, i: int, segment_id: int) -> StrokePattern:
        """The pattern of stroke ``i`` of strokes already on this model's grid (an
        :class:`~patterns.pca.AlignedStrokes` with this ``q_ref`` and ``hit_index``), named by its segment id."""
        pat = self.pattern_from_features(aligned.features[i], aligned.times[i], f"stroke {segment_id}",
                                         aligned.rates[i], aligned.accelerations[i])
        pat.t0 = float(aligned.times[i, 0])
        return pat

    def representative(self) -> StrokePattern:
        """The demonstrated pattern nearest the mean stroke (smallest PCA score norm)."""
        return self.patterns[int(np.argmin(np.linalg.norm(self.pca.scores_, axis=1)))]

    def mean_pattern(self, shift_to=None) -> StrokePattern:
        """The mean stroke as a pattern; ``shift_to`` (3,) translates it so the hit is there (m)."""
        f = self.pca.mean_.copy()
        if shift_to is not None:
            f[:, :3] += np.asarray(shift_to, dtype=float) - f[self.hit_index, :3]
        return self.pattern_from_features(f, self.mean_times, "mean stroke")

    # ------------------------------------------------------------------ synthesis
    def predictor(self, method: str = "lwr+condition", use_velocity: bool = False) -> ScorePredictor:
        """The fitted score predictor for ``method`` (cached); inputs hit position [+ hit velocity]."""
        key = (method, bool(use_velocity))
        if key not in self._predictors:
            x = np.hstack([self.hit_positions, self.hit_velocities]) if use_velocity else self.hit_positions
            self._predictors[key] = ScorePredictor(method).fit(x, self.pca.scores_, self.durations,
                                                               self.pca.explained_variance_)
        return self._predictors[key]

    def constraint(self, observations, times: np.ndarray | None = None, sigma_position: float = 0.005,
                   sigma_rotation: float = 0.25, sigma_velocity: float = 0.05):
        """Linear observation ``(H (c, m), offset (c,), target (c,), sigma (c,))`` of the scores.

        Parameters
        ----------
        observations : list of (grid index, position (3,) | None, quaternion (4,) | None[, velocity (3,) | None])
            Known poses (m, world frame; ``[w, x, y, z]``) and paddle velocities (m/s) on the grid.
        times : ndarray, shape (n,), optional
            Grid times (s), needed for velocity observations (a velocity is the cubic-spline
            derivative of the grid positions, linear in the scores).
        sigma_position, sigma_rotation, sigma_velocity : float
            Observation standard deviations (m, rad, m/s). Orientation is a weak observation by
            default: in the simulated sessions conditioning hard on orientations made the
            synthesised positions worse (the retarget then sets the requested orientations exactly).
        """
        comps, mean = self.pca.components_, self.pca.mean_
        rows, offs, targets, sig = [], [], [], []
        for ob in observations:
            idx, pos, q = ob[:3]
            vel = ob[3] if len(ob) > 3 else None
            if pos is not None:
                rows.append(comps[:, idx, :3].T)
                offs.append(mean[idx, :3])
                targets.append(np.asarray(pos, dtype=float).reshape(3))
                sig.append(np.full(3, sigma_position))
            if q is not None:
                rows.append(comps[:, idx, 3:].T)
                offs.append(mean[idx, 3:])
                targets.append(to_rotvec(np.asarray(q, dtype=float).reshape(4), self.q_ref))
                sig.append(np.full(3, sigma_rotation))
            if vel is not None:
                d = CubicSpline(times, np.eye(len(times)))(times[idx], 1)          # (n,)
                rows.append(np.einsum("j,mjc->cm", d, comps[:, :, :3]))
                offs.append(d @ mean[:, :3])
                targets.append(np.asarray(vel, dtype=float).reshape(3))
                sig.append(np.full(3, sigma_velocity))
        return np.concatenate(rows), np.concatenate(offs), np.concatenate(targets), np.concatenate(sig)

    def synthesize(self, hit_position, hit_quaternion=None, hit_velocity=None, start_pose=None, end_pose=None,
                   hit_time: float | None = None, duration: float | None = None,
                   method: str = "lwr+condition", exact: bool = True) -> StrokePattern:
        """A stroke for a new hitting point.

        Parameters
        ----------
        hit_position : array (3,)
            Requested hitting position (m, world frame). Far outside the demonstrated hits →
            :class:`patterns.generalize.ExtrapolationWarning` saying how far.
        hit_quaternion : array (4,), optional
            Requested hitting orientation; default the predicted one.
        hit_velocity : array (3,), optional
            Requested paddle velocity at the hit (m/s, world frame; the impact velocity
            of Matsushima et al.'s virtual targets, see :mod:`patterns.generalize`);
            used as a regression input and, by the conditioning methods, as an observation.
        start_pose, end_pose : (position (3,), quaternion (4,) or None), optional
            Initial and final paddle poses (the paper fits the spline "according to the initial and
            final poses"); the conditioning methods condition the scores on them.
        hit_time, duration : float, optional
            The motion interval: stroke-relative hitting time and duration (s); default predicted.
        method : str
            One of :data:`patterns.generalize.METHODS`.
        exact : bool
            Retarget so the pattern passes exactly through the given poses at the given times.
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        x = np.asarray(hit_position, dtype=float).reshape(-1)
        check_hit(self.hit_positions, x)
        n, h = self.n_points, self.hit_index
        use_vel = hit_velocity is not None
        inp = np.concatenate([x, np.asarray(hit_velocity, dtype=float).reshape(3)]) if use_vel else x
        if use_vel and not np.isfinite(inp).all():
            raise InputError("hit velocity must be 3 finite numbers (m/s)", field="hit_velocity")
        pred = self.predictor(method, use_vel)
        _, (pre, post) = pred.predict(inp)
        pre = pre if hit_time is None else float(hit_time)
        post = post if duration is None else float(duration) - pre
        pre = max(pre, 0.2 * self.durations[:, 0].min())
        post = max(post, 0.2 * self.durations[:, 1].min())
        times = grid_times(h, n, pre, post)
        obs = [(h, x, hit_quaternion, hit_velocity)]
        for idx, pose in ((0, start_pose), (n - 1, end_pose)):
            if pose is not None:
                obs.append((idx, pose[0], pose[1]))
        scores, _ = pred.predict(inp, self.constraint(obs, times))
        pat = self.pattern_from_features(self.pca.inverse_transform(scores), times)
        if exact:
            pat = pat.retarget(start_pose=start_pose, hit_pose=(x, hit_quaternion), end_pose=end_pose)
        pat.source = f"synthesised ({method})"
        return pat

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        pre, post = self.durations.mean(axis=0)
        return {
            "format": FORMAT,
            "version": VERSION,
            "units": UNITS,
            "frame": FRAME,
            "spline": {"type": SPLINE_TYPE, "degree": 5, "continuity": "C2",
                       "boundary": "clamped: first/last knot poses with their velocities and accelerations",
                       "orientation": "cubic spline of rotation vectors r = log(q * q_hit^-1), q = exp(r) * q_hit"},
            "grid": {"n_points": self.n_points, "hit_index": self.hit_index,
                     "mean_pre_duration": float(pre), "mean_post_duration": float(post),
                     "reference_quaternion": self.q_ref.tolist()},
            "knots": {"indices": self.knot_indices.tolist(),
                      "mean_times": self.mean_times[self.knot_indices].tolist(),
                      "rule": self.info.get("knot_rule", "")},
            "learning": {k: v for k, v in self.info.items() if k != "knot_rule"},
            "pca": self.pca.to_dict(),
            "demonstrations": {"segment_ids": self.segment_ids.tolist(), "hit_positions": self.hit_positions.tolist(),
                               "hit_velocities": self.hit_velocities.tolist(), "durations": self.durations.tolist()},
            "patterns": [dict(p.to_dict(), segment_id=int(s)) for p, s in zip(self.patterns, self.segment_ids)],
        }

    def save(self, path: str | Path) -> Path:
        """Write patterns.json atomically."""
        return write_text(path, json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n")

    @classmethod
    def from_dict(cls, d: dict, source=None) -> "PatternSet":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise InputError(f"not a {FORMAT} file", file=source, field="format")
        if d.get("version") != VERSION:
            raise InputError(f"unsupported version {d.get('version')!r} (this strokelab reads {VERSION})",
                             file=source, field="version")
        key = "?"
        try:
            key = "pca"
            pca = StrokePCA.from_dict(d["pca"])
            key = "grid"
            g = d["grid"]
            hit, q_ref = int(g["hit_index"]), np.asarray(g["reference_quaternion"], dtype=float)
            key = "knots"
            knots = np.asarray(d["knots"]["indices"], dtype=int)
            key = "demonstrations"
            dem = d["demonstrations"]
            ids = np.asarray(dem["segment_ids"], dtype=int)
            hits = np.asarray(dem["hit_positions"], dtype=float).reshape(-1, 3)
            dur = np.asarray(dem["durations"], dtype=float).reshape(-1, 2)
            vel = np.asarray(dem["hit_velocities"], dtype=float).reshape(-1, 3)
            key = "patterns"
            pats = [StrokePattern.from_dict(p) for p in d["patterns"]]
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"malformed content ({type(exc).__name__}: {exc})", file=source, field=key) from None
        if pca.mean_.shape != (int(g["n_points"]), 6) or not (0 < hit < pca.mean_.shape[0] - 1):
            raise InputError("grid does not match the PCA model", file=source, field="grid")
        if not (len(ids) == len(hits) == len(dur) == len(vel) == len(pats) == pca.scores_.shape[0]):
            raise InputError("demonstration arrays differ in length", file=source, field="demonstrations")
        return cls(pca, hit, q_ref, knots, pats, ids, hits, dur, vel, dict(d.get("learning", {}),
                                                                     knot_rule=d["knots"].get("rule", "")))

    @classmethod
    def load(cls, path: str | Path) -> "PatternSet":
        """Read patterns.json; raises InputError on a missing or malformed file."""
        path = Path(path)
        return cls.from_dict(read_json_object(path), source=path)


def learn(strokes: StrokeSet, n_knots: int = 10, n_components: int | float = 0.999,
          angle_scale: float = ANGLE_SCALE, compaction_tolerance: float = 0.002,
          candidates: str = "compacted", progress=None) -> PatternSet:
    """Learn stroke patterns from demonstrated strokes.

    Parameters
    ----------
    strokes : StrokeSet
        k equal-length strokes (k > number of modes).
    n_knots : int
        Knots per pattern (start, hit and end included), >= 3.
    n_components : int or float
        PCA modes, or the fraction of variance to keep.
    angle_scale : float
        Weight of orientation (m/rad) in the PCA and the compaction.
    compaction_tolerance : float
        Douglas–Peucker tolerance (m, scaled metric).
    candidates : {"compacted", "all"}
        Candidate knot points: those the compaction keeps, or every grid point.
    progress : callable, optional
        ``progress(done, total)`` over the 5 steps (each named in the code by its message).
    """
    steps = iter(range(1, 6))
    say = (lambda msg: progress(next(steps), 5)) if progress is not None else (lambda msg: None)
    check_strokes(strokes, min_strokes=3)
    n = strokes.n_points
    if not (isinstance(n_knots, (int, np.integer)) and 3 <= n_knots <= n):
        raise InputError(f"number of knots must be an integer in [3, {n}], got {n_knots}", field="n_knots")
    if candidates not in ("compacted", "all"):
        raise ValueError("candidates must be 'compacted' or 'all'")
    aligned = align_strokes(strokes)
    say("aligned strokes on the hit")
    pca = StrokePCA(n_components, angle_scale).fit(aligned)
    say(f"PCA: {pca.n_components_} modes, {100 * pca.explained_variance_ratio_.sum():.2f}% of the variance")
    comp = compact_strokes(aligned.times, aligned.features, compaction_tolerance, angle_scale)
    say(f"compaction keeps {100 * comp.reduction_ratio:.1f}% of the points")
    h = aligned.hit_index
    cand = comp.union if candidates == "compacted" else None
    if cand is not None and len(set(cand.tolist()) - {0, h, n - 1}) < n_knots - 3:
        cand = None  # too few compacted points for the requested knots: allow every point
    durations = np.column_stack([aligned.pre_durations, aligned.post_durations])
    times = grid_times(h, n, *durations.mean(axis=0))
    knots = pca_knots(pca, times, h, n_knots, candidates=cand)
    say(f"knots at grid points {knots.tolist()}")
    ps = PatternSet(pca, h, aligned.q_ref, knots, [], strokes.segment_ids.copy(),
                    aligned.hit_positions.copy(), durations, aligned.rates[:, h, :3].copy(),
                    {"knot_rule": "exact minimisation (dynamic programming) of the training strokes' "
                                  "spline error in the PCA subspace, hit always a knot",
                     "knot_candidates": "compacted" if cand is not None else "all",
                     "n_knots": int(n_knots), "angle_scale": float(angle_scale),
                     "compaction_tolerance": float(compaction_tolerance),
                     "compaction_ratio": comp.reduction_ratio,
                     "explained_variance_kept": float(pca.explained_variance_ratio_.sum())})
    # the training strokes are already on the model's grid: align_strokes works stroke by stroke, so
    # aligned row i is what fit_stroke(strokes, i) would align again
    ps.patterns = [ps.aligned_pattern(aligned, i, int(sid)) for i, sid in enumerate(strokes.segment_ids)]
    say(f"{len(ps.patterns)} patterns")
    if not all(math.isfinite(p.duration) for p in ps.patterns):
        raise InputError("a pattern came out non-finite")
    return ps
