"""Study: stroke type from world-frame swing templates, by DTW and by a session-robust vote (issue 20, eighth session).

Per stroke of the 26 stroke sessions of ../shared/data/applewatch-sessions (the refined bouts, as
benchmarks/real_play_invariance.py, whose :class:`Strokes` this reuses), two new ideas and their
combination, each leave-one-session-out (LOSO) and leave-one-block-out (LOBO):

1. **The swing in a world frame** (:func:`world_frame`). The watch's attitude over ±1 s of the peak is
   integrated from the gyro (relative to the peak sample), so the angular rate and specific force of every
   sample are expressed in one frame fixed to the ground for the stroke; that frame is turned so that z is
   up (the gait check's up direction, averaged over the window once carried into the peak frame) and x is
   the main horizontal axis of the angular rate over ±0.3 s (signed so that the peak rate's x is positive).
   The angular rate of the rigid forearm–watch body in a ground frame does not depend on how the watch
   sits on the wrist (strap position, wrist angle, the watch worn turned): every earlier frame (sensor,
   gravity/forearm, principal) was a frame of the watch. Yaw has no reference without a magnetometer, so
   it is fixed by the swing axis.
2. **Time-warping-invariant templates**: dynamic time warping (:func:`dtw_matrix`, Sakoe–Chiba band ``r``
   samples, squared Euclidean cost over the 6 world channels, gyro in 10 rad/s and force in 10 m/s²,
   fixed a priori) between every pair of strokes over ±0.6 s; ``r`` = 0 is the plain Euclidean distance.
3. **A session-robust decision** (:func:`session_vote`), aimed at the failure every earlier look found:
   a stroke lies nearer its own recording block's other types than its type in other blocks, so the
   held-out session's block mate in training captures it (LOSO). Here each training session s gets the
   distance ``d_s`` of the stroke to s (the mean of its ``k`` nearest strokes of s), and each type the
   *median* of ``d_s`` over its training sessions: one close session (the block mate) cannot win a type
   on its own, the type must be near across its sessions, i.e. across days. Beside it the plain
   nearest-neighbour rule (``kNN``, k nearest strokes) and the nearest session (``min`` over sessions,
   the block-mate-prone rule).

The decisions run on the DTW distances of the world frame, on the Euclidean distances of the same
windows, and on the shipped type features (:data:`segment.train.TYPE_FEATURES`, standardised by the
training strokes and clipped to ±2, as the shipped classifier sees them). Probabilities: softmax of
``−score / τ``. The band ``r``, ``k`` and ``τ`` are chosen by leave-one-block-out over the outer fold's
training blocks (nested; accuracy for ``r`` and ``k``, the log-likelihood of the inner held-out calls for
``τ``); the held-out session or block is never seen. ``ensemble``: the geometric mean, equal weights fixed
a priori, with the shipped classifier's probabilities on the same folds. Smoothed: along each session with
the shipped ``type_switch``.

Part 2 puts the ground frame's window statistics under the shipped classifier and prints the sign of the
rate about the vertical at the peak against the hand (``_right`` / ``_left``) per block. Part 3 calibrates
each session's watch attitude, without labels, from its quiet samples (:func:`rest_up`: the minimal rotation
onto the mean quiet up direction of all sessions) and recomputes the shipped features.

Measured (2001 strokes; LOSO / LOBO smoothed, overall): shipped 63.0 / 74.5 %; ground-frame DTW k-NN
45.0 / 58.1 %, session median 47.8 / 52.8 %; watch-frame DTW k-NN 47.0 / 57.7 %; shipped features k-NN
50.2 / 71.7 %, session median 55.1 / 70.5 % (ensemble with the shipped classifier 59.7 / 75.8 %);
ground-frame statistics 54.4 / 64.0 %; rest-pose calibrated 55.2 / 72.1 %. None beats the shipped
classifier on both protocols; nothing here is shipped (data/models/README.md, "An eighth look", has the
per-type figures, the confusion matrices and what was learnt).

Usage: ``python benchmarks/real_play_dtw.py [--part 1|2|3] [--bands 0,3,6,10] [--rules knn,min,median]
[--reps world,sensor,features]`` (part 1: about 10 minutes on a loaded 2-core machine, the DTW matrices
about a minute of it).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_play import TYPES  # noqa: E402  (also sets the thread variables)
from real_play_invariance import (HALF, Strokes, _fit_proba, figure, load_strokes, outer, smoothed,  # noqa: E402
                                  window_stats)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from mocap.base.rotations import exp_matrix, rotation_between, to_matrix  # noqa: E402
from segment.bouts import BoutSignals, bout_features  # noqa: E402
from segment.stroke_model import type_accuracy  # noqa: E402
from segment.train import TYPE_FEATURES  # noqa: E402

CORE = 30
"""Half-width (samples, 0.6 s at 50 Hz) of the compared window around the peak."""
AXIS = 15
"""Half-width (samples, 0.3 s) over which the main horizontal swing axis is found."""
SCALE = np.array([10.0, 10.0, 10.0, 10.0, 10.0, 10.0])
"""Units of the compared channels (gyro rad/s, force m/s²), fixed a priori."""
KS = (1, 5, 15)
TAUS = (0.03, 0.1, 0.3, 1.0, 3.0, 10.0)
"""Temperatures (relative to the median training score) searched for the probabilities."""


def peak_attitudes(gyro: np.ndarray, dt: float = 0.02) -> np.ndarray:
    """Attitude (n, T, 3, 3) of the watch at every sample relative to the centre (peak) sample: R[:, k]
    maps sensor-frame vectors at sample k into the sensor frame of the peak, integrated from the
    angular rate ``gyro`` (n, T, 3, rad/s, sensor frame) with the mean rate of each step."""
    n, T = gyro.shape[:2]
    c = T // 2
    R = np.empty((n, T, 3, 3))
    R[:, c] = np.eye(3)
    for k in range(c, T - 1):                     # forward: R_{k+1} = R_k exp(ω dt)
        R[:, k + 1] = R[:, k] @ exp_matrix(0.5 * (gyro[:, k] + gyro[:, k + 1]) * dt)
    for k in range(c, 0, -1):                     # backward: R_{k-1} = R_k exp(-ω dt)
        R[:, k - 1] = R[:, k] @ exp_matrix(-0.5 * (gyro[:, k] + gyro[:, k - 1]) * dt)
    return R


def world_frame(W: np.ndarray) -> np.ndarray:
    """Angular rate and specific force (n, T, 6) of windows W (n, T, 9: gyro, force, up; sensor frame,
    peak at the centre) in the stroke's ground frame: z up, x the main horizontal swing axis (over ±AXIS
    samples of the peak, signed so that the peak rate's x is ≥ 0), y = z × x. Units as W."""
    R = peak_attitudes(W[..., 0:3])
    w = np.einsum("ntij,ntj->nti", R, W[..., 0:3])
    f = np.einsum("ntij,ntj->nti", R, W[..., 3:6])
    u = np.einsum("ntij,ntj->nti", R, W[..., 6:9]).mean(1)
    z = u / np.linalg.norm(u, axis=1, keepdims=True)
    c = W.shape[1] // 2
    h = w[:, c - AXIS:c + AXIS + 1]
    h = h - (h @ z[:, :, None]) * z[:, None, :]
    _, _, Vt = np.linalg.svd(h, full_matrices=False)
    x = Vt[:, 0] - (Vt[:, 0] * z).sum(1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    x *= np.where((w[:, c] * x).sum(1) < 0, -1.0, 1.0)[:, None]
    E = np.stack([x, np.cross(z, x), z], axis=1)          # rows: the frame's axes in the peak sensor frame
    return np.concatenate([np.einsum("nij,ntj->nti", E, w), np.einsum("nij,ntj->nti", E, f)], axis=-1)


@njit(cache=True)
def _dtw_all(X, r):  # pragma: no cover - compiled
    n, T, c = X.shape
    D = np.zeros((n, n))
    acc = np.full((T + 1, T + 1), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            for a in range(T + 1):             # only the band and its edge are ever read
                for b in range(max(0, a - r - 1), min(T, a + r + 1) + 1):
                    acc[a, b] = np.inf
            acc[0, 0] = 0.0
            for a in range(1, T + 1):
                for b in range(max(1, a - r), min(T, a + r) + 1):
                    d = 0.0
                    for k in range(c):
                        e = X[i, a - 1, k] - X[j, b - 1, k]
                        d += e * e
                    m = acc[a - 1, b - 1]
                    if acc[a - 1, b] < m:
                        m = acc[a - 1, b]
                    if acc[a, b - 1] < m:
                        m = acc[a, b - 1]
                    acc[a, b] = d + m
            D[i, j] = D[j, i] = np.sqrt(acc[T, T])
    return D


def dtw_matrix(X: np.ndarray, band: int) -> np.ndarray:
    """Pairwise DTW distances (n, n) between series X (n, T, c) within a Sakoe–Chiba band of ``band``
    samples (0: Euclidean), squared Euclidean cost per sample pair, square root of the path's sum."""
    X = np.ascontiguousarray(X, dtype=float)
    if band == 0:
        flat = X.reshape(len(X), -1)
        sq = (flat ** 2).sum(1)
        return np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2 * flat @ flat.T, 0.0))
    return _dtw_all(X, int(band))


def feature_distances(F: np.ndarray, tr: np.ndarray, clip: float = 2.0) -> np.ndarray:
    """Euclidean distances (n, n) of features F (n, d) standardised by the rows ``tr`` and clipped to ±clip."""
    mu, sd = F[tr].mean(0), F[tr].std(0)
    Z = np.clip((F - mu) / np.where(sd > 1e-12, sd, 1.0), -clip, clip)
    return dtw_matrix(Z[:, :, None], 0)


# ---------------------------------------------------------------- decisions

def session_distances(D: np.ndarray, te: np.ndarray, tr: np.ndarray, sess: np.ndarray, k: int):
    """Distance (m, S) of every test stroke (indices ``te``) to every training session (the mean of its ``k``
    nearest strokes of that session), and the training sessions' ids (S,)."""
    ids = np.unique(sess[tr])
    out = np.empty((len(te), len(ids)))
    for j, s in enumerate(ids):
        sub = D[np.ix_(te, tr[sess[tr] == s])]
        kk = min(k, sub.shape[1])
        out[:, j] = np.partition(sub, kk - 1, axis=1)[:, :kk].mean(1)
    return out, ids


def type_scores(D: np.ndarray, te: np.ndarray, tr: np.ndarray, y: np.ndarray, sess: np.ndarray, k: int,
                rule: str) -> np.ndarray:
    """Score (m, 5) of every type for every test stroke (lower: nearer; inf for a type not in training).

    ``knn``: the mean of the k nearest training strokes of the type; ``min``: the nearest training session
    of the type (:func:`session_distances`); ``median``: the median over the type's training sessions.
    """
    S = np.full((len(te), len(TYPES)), np.inf)
    if rule == "knn":
        for c in np.unique(y[tr]):
            sub = D[np.ix_(te, tr[y[tr] == c])]
            kk = min(k, sub.shape[1])
            S[:, c] = np.partition(sub, kk - 1, axis=1)[:, :kk].mean(1)
        return S
    d, ids = session_distances(D, te, tr, sess, k)
    stype = np.array([y[sess == s][0] for s in ids])
    for c in np.unique(stype):
        S[:, c] = (np.median if rule == "median" else np.min)(d[:, stype == c], axis=1)
    return S


def probabilities(S: np.ndarray, tau: float) -> np.ndarray:
    """Softmax (m, 5) of −(score / the stroke's best score − 1) / τ: scale-free in the distances."""
    rel = S / np.maximum(S.min(1, keepdims=True), 1e-12) - 1.0
    e = np.exp(-(rel - rel.min(1, keepdims=True)) / tau)
    return e / e.sum(1, keepdims=True)


def nested_decision(Ds: dict, st: Strokes, tr: np.ndarray, te: np.ndarray, rule: str, chosen: list) -> np.ndarray:
    """Probabilities (m, 5) of the test strokes by ``rule`` on the distances ``Ds`` {band: (n, n)}; the band
    and k by accuracy, then τ by log-likelihood, leave-one-block-out over the training blocks (nested)."""
    options = [(b, k) for b in Ds for k in KS]
    right = {o: 0 for o in options}
    held = {o: [] for o in options}
    tri = np.flatnonzero(tr)
    for blk in np.unique(st.blk[tri]):
        itr, ite = tri[st.blk[tri] != blk], tri[st.blk[tri] == blk]
        for o in options:
            S = type_scores(Ds[o[0]], ite, itr, st.y, st.sess, o[1], rule)
            right[o] += int((S.argmin(1) == st.y[ite]).sum())
            held[o].append((S, st.y[ite]))
    best = max(options, key=lambda o: right[o])
    S_in = np.concatenate([s for s, _ in held[best]])
    y_in = np.concatenate([t for _, t in held[best]])
    ll = [np.log(probabilities(S_in, t)[np.arange(len(y_in)), y_in] + 1e-12).sum() for t in TAUS]
    tau = TAUS[int(np.argmax(ll))]
    chosen.append((*best, tau))
    return probabilities(type_scores(Ds[best[0]], np.flatnonzero(te), tri, st.y, st.sess, best[1], rule), tau)


# ---------------------------------------------------------------- protocol and report

def shipped_proba(st: Strokes, tr: np.ndarray, te: np.ndarray) -> np.ndarray:
    """The shipped type classifier's probabilities (m, 5) (C 1, clip 2, the shipped features)."""
    return _fit_proba(st.F[tr], st.y[tr], st.F[te])


def run_variant(st: Strokes, dists, rule: str, shipped: dict) -> tuple:
    """Cells (LOSO, LOBO × alone, smoothed, ensemble alone, ensemble smoothed) of one variant, the
    nested choices, and the smoothed LOSO / LOBO probabilities; ``dists(tr) → {band: (n, n)}``."""
    cells, picks, probs = [], [], []
    for key, groups in (("loso", st.sess), ("lobo", st.blk)):
        chosen = []
        P = outer(st, groups, lambda tr, te: nested_decision(dists(tr), st, tr, te, rule, chosen))
        E = np.sqrt(P * shipped[key])
        E /= E.sum(1, keepdims=True)
        cells += [figure(st.y, P), figure(st.y, smoothed(st, P)), figure(st.y, E), figure(st.y, smoothed(st, E))]
        picks.append(", ".join(f"{v} ×{chosen.count(v)}" for v in sorted(set(chosen))))
        probs.append(smoothed(st, P))
    return cells, picks, probs


def confusion(y: np.ndarray, P: np.ndarray) -> str:
    _, m = type_accuracy(np.array(TYPES)[y], np.array(TYPES)[P.argmax(1)], TYPES)
    return " ".join(" ".join(f"{v:d}" for v in line).join("[]") for line in m)


def part_linear(st: Strokes) -> None:
    """The world frame under the shipped classifier (no choice made), and the sign of the angular rate
    about the vertical at the peak against the hand of the forehand / backhand types."""
    Wf = world_frame(st.W)
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))                        # a rotation, not a reflection
    turned = world_frame(np.concatenate([st.W[..., k:k + 3] @ R.T for k in (0, 3, 6)], axis=-1))
    print(f"== the watch turned on the wrist by a random rotation: the world-frame series change by at most "
          f"{np.abs(turned - Wf).max():.1e} (rad/s, m/s²)")
    stats = window_stats(Wf, st.shape)
    print("== world-frame window statistics (min, max, std, mean over ±0.5 s + shape) with the shipped classifier")
    print(f"  {'features':<24} {'LOSO alone':<24} {'LOSO smoothed':<24} {'LOBO alone':<24} {'LOBO smoothed':<24}")
    for name, X in (("shipped", st.F), ("world stats", stats), ("shipped + world stats", np.hstack([st.F, stats[:, :24]]))):
        cells = []
        for groups in (st.sess, st.blk):
            P = outer(st, groups, lambda tr, te: _fit_proba(X[tr], st.y[tr], X[te]))
            cells += [figure(st.y, P), figure(st.y, smoothed(st, P))]
        print(f"  {name:<24} " + " ".join(f"{c:<24}" for c in cells), flush=True)
    wz = Wf[:, Wf.shape[1] // 2, 2]
    hand = np.array([1 if TYPES[c].endswith("_right") else -1 if TYPES[c].endswith("_left") else 0 for c in st.y])
    print("== sign of the angular rate about the vertical at the peak = the hand (+ forehand _right, − backhand "
          "_left), per recording block (block strokes excluded):")
    for blk in np.unique(st.blk):
        m = (hand != 0) & (st.blk == blk)
        print(f"  {blk:<18} {100 * np.mean(np.sign(wz[m]) == hand[m]):5.1f} % of {m.sum()} strokes")
    for s, name in enumerate(st.names):
        m = st.sess == s
        print(f"    {name:<42} median ω_z at the peak {np.median(wz[m]):+6.1f} rad/s")


def rest_up(signals: BoutSignals) -> tuple:
    """The up direction (3,, unit, sensor frame) of a session's quiet samples (``|ω|`` < 1 rad/s and
    ``| |f| − g |`` < 1 m/s²: the wrist held still between strokes; the median of the unit force) and
    the share of such samples."""
    f = signals.vectors[:, 3:]
    quiet = (signals.activity < 1.0) & (np.abs(signals.second) < 1.0)
    u = np.median(f[quiet] / np.linalg.norm(f[quiet], axis=1, keepdims=True), axis=0)
    return u / np.linalg.norm(u), float(quiet.mean())


def part_rest_pose(st: Strokes) -> None:
    """Per-session attitude calibration, unsupervised: every session's signals turned by the minimal rotation
    taking its quiet samples' up direction onto the mean of all sessions' (no labels), the shipped type
    features recomputed, the shipped classifier."""
    ups = [rest_up(sig) for sig in st.signals]
    target = np.mean([u for u, _ in ups], axis=0)
    F = []
    for (u, _), sig, ref in zip(ups, st.signals, st.bouts):
        R = to_matrix(rotation_between(u, target))
        vec = np.hstack([sig.vectors[:, :3] @ R.T, sig.vectors[:, 3:] @ R.T])
        turned = BoutSignals(sig.t, sig.activity, sig.second, vec, sig.kind)
        F.append(bout_features(turned, ref)[TYPE_FEATURES].to_numpy(float))
    X = np.concatenate(F)
    print("== the watch's attitude calibrated per session from its quiet samples (up direction, sensor frame):")
    for name, (u, q) in zip(st.names, ups):
        print(f"    {name:<42} up {' '.join(f'{v:+.2f}' for v in u)} ({100 * q:.0f} % of the samples quiet)")
    for label, Z in (("shipped", st.F), ("calibrated", X)):
        cells = []
        for groups in (st.sess, st.blk):
            P = outer(st, groups, lambda tr, te: _fit_proba(Z[tr], st.y[tr], Z[te]))
            cells += [figure(st.y, P), figure(st.y, smoothed(st, P))]
        print(f"  {label:<24} " + " ".join(f"{c:<24}" for c in cells), flush=True)


def part_distances(st: Strokes, args) -> None:
    """Every distance representation × decision rule, both protocols, alone / smoothed / ensemble."""
    bands = [int(b) for b in args.bands.split(",")]
    core = slice(HALF - CORE, HALF + CORE + 1)
    series = {"world": lambda: world_frame(st.W)[:, core] / SCALE, "sensor": lambda: st.W[:, core, :6] / SCALE}
    fixed = {}
    for rep in args.reps.split(","):
        if rep in series:
            X, t0 = series[rep](), time.process_time()
            fixed[rep] = {b: dtw_matrix(X, b) for b in bands}
            print(f"  {rep}: DTW matrices for bands {bands} in {time.process_time() - t0:.0f} s CPU", flush=True)
    shipped = {key: outer(st, g, lambda tr, te: shipped_proba(st, tr, te)) for key, g in (("loso", st.sess),
                                                                                         ("lobo", st.blk))}
    print("== overall (block/flip_left/flip_right/topspin_left/topspin_right); ensemble = geometric mean with "
          "the shipped classifier")
    heads = [f"{p} {w}" for p in ("LOSO", "LOBO") for w in ("alone", "smoothed", "ens. alone", "ens. smoothed")]
    print(f"  {'variant':<22} " + " ".join(f"{h:<24}" for h in heads))
    print(f"  {'shipped classifier':<22} " + " ".join(
        f"{c:<24}" for key in ("loso", "lobo") for c in (figure(st.y, shipped[key]),
                                                       figure(st.y, smoothed(st, shipped[key])), "", "")))
    for rep in args.reps.split(","):
        dists = (lambda tr, rep=rep: fixed[rep]) if rep in fixed else (lambda tr: {0: feature_distances(st.F, tr)})
        for rule in args.rules.split(","):
            cells, picks, probs = run_variant(st, dists, rule, shipped)
            print(f"  {rep + ' ' + rule:<22} " + " ".join(f"{c:<24}" for c in cells), flush=True)
            print(f"    nested (band, k, τ): LOSO {picks[0]}; LOBO {picks[1]}")
            print(f"    confusion smoothed LOSO {confusion(st.y, probs[0])}; LOBO {confusion(st.y, probs[1])}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", type=int, choices=(1, 2, 3), help="1: the distance decisions, 2: the world "
                        "frame with the shipped classifier and the hand's sign, 3: the rest-pose calibration")
    parser.add_argument("--bands", default="0,3,6,10", help="Sakoe–Chiba bands (samples) searched, nested")
    parser.add_argument("--rules", default="knn,min,median")
    parser.add_argument("--reps", default="world,sensor,features")
    args = parser.parse_args(argv)
    st = load_strokes()
    parts = {2: lambda: part_linear(st), 3: lambda: part_rest_pose(st), 1: lambda: part_distances(st, args)}
    for number, run in parts.items() if st is not None else ():
        if args.part in (None, number):
            run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
