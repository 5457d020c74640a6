"""Study: is the stroke-type error a session shift, and do invariant frames or a robust classifier mend it (issue 20, seventh session).

Per stroke of the 26 stroke sessions of ../shared/data/applewatch-sessions (the refined bouts, in time
order, as benchmarks/real_play_types.py), two parts:

1. **Diagnosis.** Per session: sampling rate and gaps, strokes, median peak ``|ω|``, bout duration and
   where the peak sits in it (are the bouts whole strokes?), the specific force along the watch's x at
   the peak (negative: the watch reversed along the forearm), the angular rate along gravity at the
   peak (its sign: forehand / backhand, or a mirrored player), and the up direction in the watch frame
   at the peak; the strokes whose peak falls on another phase of the swing; the sessions the block mates in
   training make worse (LOSO against LOBO). Then, per feature set, how the variance of the standardised features splits: between
   types, between sessions of one type, between recording blocks (η², mean over the features), and the
   nearest-session-mean check (is a stroke's session's mean nearer a same-type session or a block mate).
2. **Variants**, each leave-one-session-out (LOSO) and leave-one-block-out (LOBO), the classifier alone
   and smoothed along each session with the shipped ``type_switch``:

   - ``shipped``: :data:`segment.train.TYPE_FEATURES`, :class:`StrokeClassifier` C 1, clip 2;
   - ``window stats``: the same kind of features recomputed from ±0.5 s windows (min, max, std, mean per
     component of gyro and specific force, + the shape features): the base the frame variants change;
   - ``gravity/forearm frame``: gyro and force expressed, sample by sample, in the frame of the up
     direction ``u`` (:func:`segment.gait.gravity_up`), the watch x axis (the forearm) made horizontal,
     and their cross product: unchanged by any turn of the watch about the forearm;
   - ``+ reversal undone``: the watch's 180° turn about its face normal undone per stroke (force x < 0
     around the peak, no labels) before the frame;
   - ``principal frame`` (``+ up``): gyro and force in each stroke's own principal axes of its angular
     rate (:func:`principal_frame`), unchanged by any turn of the watch (and the up direction in them);
   - ``amplitude-normalised``: every component divided by the stroke's peak norm (gyro by peak ``|ω|``,
     force by peak ``|f|``), log peaks kept in the shape features;
   - ``time-warped``: the window spans ``WARP`` half-widths of the stroke's own ``|ω|`` peak (half-maximum
     crossings) on each side instead of ±0.5 s, resampled to 41 points;
   - ``rotation augmentation``: training strokes copied with the watch turned about the forearm axis (x)
     by angles spread over ±``A`` (``A`` chosen nested), shipped features recomputed on the turned signals;
   - ``invariant selection``: the features ranked on the training strokes by the ratio of their
     between-type to their between-session-within-type variance, the top ``k`` kept, ``k`` and ``C``
     chosen nested (fewer, session-stable features, stronger regularisation).
   - ``cut-independent shipped``: the shipped features that depend on where the bout was cut
     (:data:`CUT_FEATURES`) replaced by the same over the fixed ±0.5 s window;
   - ``nuisance projection``: the ``r`` directions in which session means deviate most from their type's
     mean projected out (``r`` nested), also after the time warp;
   - ``session-penalised discriminant``: the 4 directions maximising the type scatter against the stroke
     scatter plus ``λ`` times the session-within-type scatter;
   - combinations: shipped + time-warped features, their ensemble (geometric mean), time warp + rotation
     augmentation; rows ending in ``fixed (sensitivity)`` fix one option and choose nothing.

Every choice (``A``, ``k``, ``C``, ``WARP``) is made by leave-one-block-out over the outer fold's training
blocks (nested); the held-out session or block is never seen.

Usage: ``python benchmarks/real_play_invariance.py [--part 1|2] [--variants NAME,...]``
(part 2: about 40 minutes on a loaded 2-core machine; the rotation augmentation and the nested rows take
most of it; the figures are in data/models/README.md, "A seventh look").
"""
from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_play import TYPES, labelled_sessions, recording_block  # noqa: E402  (also sets the thread variables)

import numpy as np  # noqa: E402

from segment.bouts import SHAPE_FEATURES, BoutSignals, bout_features  # noqa: E402
from segment.gait import gravity_up  # noqa: E402
from segment.rhythm import refine_bouts  # noqa: E402
from segment.stroke_model import NON_STROKE, type_accuracy  # noqa: E402
from segment.stroke_types import StrokeClassifier  # noqa: E402
from segment.train import TYPE_C, TYPE_CLIP, TYPE_FEATURES, TYPE_SWITCH  # noqa: E402
from segment.type_context import smooth_types  # noqa: E402

HALF = 50
"""Half-width (samples, 1.0 s at 50 Hz) of the raw window kept around each stroke's peak."""
CORE = 25
"""Half-width (samples, 0.5 s) of the window of the statistics (the shipped features' ±0.5 s)."""
ANGLES = (0.0, 20.0, 45.0, 90.0)
"""Largest turn (degrees) about the forearm of the rotation augmentation, chosen nested."""
COPIES = 4
"""Turned copies per training stroke (angles evenly spread over ±A, 0 excluded)."""
KS = (5, 10, 20, 34)
CS = (0.03, 0.3, 1.0)
WARPS = (1.5, 2.5, 4.0)
"""Half-widths of the stroke's own peak on each side of the time-warped window, chosen nested."""


class Strokes:
    """Per stroke of the stroke sessions: raw windows, shipped features, labels, groups.

    Attributes: ``W`` (n, 2·HALF+1, 9) gyro, specific force, up (sensor frame); ``F`` (n, d) shipped type
    features; ``shape`` (n, 10) shape features; ``y`` (n,) TYPES indices; ``sess``, ``blk`` (n,) groups;
    ``names``; ``signals``/``bouts`` per session (for the rotated copies).
    """

    def __init__(self, sessions: list):
        W, F, shape, y, sess, blk = [], [], [], [], [], []
        self.names, self.signals, self.bouts = [], [], []
        for name, _, sig, bouts, feat, lab in sessions:
            if lab[0] == NON_STROKE:
                continue
            ref = refine_bouts(sig.t, sig.activity, bouts)
            hit = np.searchsorted(sig.t, ref["hit_time"].to_numpy(float))
            v = np.hstack([sig.vectors, gravity_up(sig.t, sig.vectors[:, :3], sig.vectors[:, 3:])])
            W.append(np.pad(v, ((HALF, HALF), (0, 0)), mode="edge")[hit[:, None] + np.arange(2 * HALF + 1)])
            F.append(feat[TYPE_FEATURES].to_numpy(float))
            shape.append(feat[SHAPE_FEATURES].to_numpy(float))
            y += [TYPES.index(c) for c in lab]
            sess += [len(self.names)] * len(lab)
            blk += [recording_block(name)] * len(lab)
            self.names.append(name)
            self.signals.append(sig)
            self.bouts.append(ref)
        self.W, self.F, self.shape = np.concatenate(W), np.concatenate(F), np.concatenate(shape)
        self.y, self.sess, self.blk = np.array(y), np.array(sess), np.array(blk)


# ---------------------------------------------------------------- representations

def window_stats(W6: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Min, max, std, mean over the ±CORE core of windows W6 (n, T, 6), with the shape features (n, 10)."""
    core = W6[:, HALF - CORE:HALF + CORE + 1] if W6.shape[1] == 2 * HALF + 1 else W6
    return np.hstack([core.min(1), core.max(1), core.std(1), core.mean(1), shape])


def undo_reversal(W: np.ndarray) -> np.ndarray:
    """Windows (n, T, 9) with the watch's 180° turn about its face normal undone where the specific force
    along x is negative around the peak (x, y of gyro, force and up negated; no labels)."""
    rev = np.median(W[:, HALF - 5:HALF + 6, 3], axis=1) < 0
    out = W.copy()
    out[np.ix_(rev, np.arange(W.shape[1]), [0, 1, 3, 4, 6, 7])] *= -1
    return out


def forearm_frame(W: np.ndarray) -> np.ndarray:
    """Gyro and force (n, T, 6) in the frame [up, forearm (watch x) made horizontal, up × forearm],
    sample by sample; unchanged by a turn of the watch about its x axis."""
    u = W[..., 6:9] / np.linalg.norm(W[..., 6:9], axis=-1, keepdims=True)
    x = np.zeros_like(u)
    x[..., 0] = 1.0
    h = x - (x * u).sum(-1, keepdims=True) * u
    h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-9)
    c = np.cross(u, h)
    out = []
    for k in (0, 3):
        v = W[..., k:k + 3]
        out += [(v * u).sum(-1), (v * h).sum(-1), (v * c).sum(-1)]
    return np.stack(out, axis=-1)


def principal_frame(W: np.ndarray) -> np.ndarray:
    """Gyro, force and up (n, T, 9) in each stroke's own principal frame: e1 the main axis of its angular
    rate over the ±CORE core (signed so that ω·e1 > 0 at the peak), e2 the second (signed so that the core's
    mean force along it is positive), e3 = e1 × e2. Unchanged by any turn of the watch on the wrist."""
    core = W[:, HALF - CORE:HALF + CORE + 1, 0:3]
    _, _, Vt = np.linalg.svd(core - core.mean(1, keepdims=True), full_matrices=False)    # (n, 3, 3) rows = axes
    e1, e2 = Vt[:, 0], Vt[:, 1]
    e1 = e1 * np.sign((W[:, HALF, 0:3] * e1).sum(-1) + 1e-12)[:, None]
    f = W[:, HALF - CORE:HALF + CORE + 1, 3:6].mean(1)
    e2 = e2 * np.sign((f * e2).sum(-1) + 1e-12)[:, None]
    E = np.stack([e1, e2, np.cross(e1, e2)], axis=1)                                     # (n, 3, 3)
    return np.concatenate([np.einsum("nij,ntj->nti", E, W[..., k:k + 3]) for k in (0, 3, 6)], axis=-1)


def amplitude_normalised(W6: np.ndarray) -> np.ndarray:
    """Windows (n, T, 6) with gyro divided by the stroke's peak |ω| and force by its peak |f| (core window)."""
    core = slice(HALF - CORE, HALF + CORE + 1)
    out = W6.copy()
    for k in (0, 3):
        peak = np.linalg.norm(W6[:, core, k:k + 3], axis=-1).max(1)
        out[..., k:k + 3] /= np.maximum(peak, 1e-6)[:, None, None]
    return out


def time_warped(W: np.ndarray, width: float, points: int = 41) -> np.ndarray:
    """Windows (n, points, 6) spanning ``width`` half-widths of the |ω| peak on each side (half-maximum
    crossings before and after the peak sample), linearly resampled."""
    g = np.linalg.norm(W[..., 0:3], axis=-1)                     # (n, T)
    half = 0.5 * g[:, HALF]
    k = np.arange(g.shape[1])
    below = g < half[:, None]
    left = np.where(below & (k < HALF), k, -1).max(1)
    right = np.where(below & (k > HALF), k, g.shape[1]).min(1)
    lo = np.maximum(HALF - width * (HALF - left), 0)
    hi = np.minimum(HALF + width * (right - HALF), g.shape[1] - 1)
    s = np.linspace(0, 1, points)
    pos = np.where(s < 0.5, HALF - (HALF - lo)[:, None] * (1 - 2 * s),
                   HALF + (hi - HALF)[:, None] * (2 * s - 1))     # (n, points) sample positions
    i0 = np.clip(np.floor(pos).astype(int), 0, g.shape[1] - 2)
    a = (pos - i0)[..., None]
    rows = np.arange(len(W))[:, None]
    return (1 - a) * W[rows, i0, :6] + a * W[rows, i0 + 1, :6]


def rotated_features(st: Strokes, angle_deg: float) -> np.ndarray:
    """Shipped type features (n, d) of every stroke with the watch turned by ``angle_deg`` about its x axis
    (the forearm): gyro and force rotated, bouts unchanged (the norms are)."""
    a = np.radians(angle_deg)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    out = []
    for sig, ref in zip(st.signals, st.bouts):
        vec = np.hstack([sig.vectors[:, :3] @ R.T, sig.vectors[:, 3:] @ R.T])
        turned = BoutSignals(sig.t, sig.activity, sig.second, vec, sig.kind)
        out.append(bout_features(turned, ref)[TYPE_FEATURES].to_numpy(float))
    return np.concatenate(out)


# ---------------------------------------------------------------- protocol

def _fit_proba(Xtr, ytr, Xte, C=TYPE_C, clip=TYPE_CLIP) -> np.ndarray:
    """Probabilities (m, 5) of the shipped classifier fitted on (Xtr, ytr), columns in TYPES order."""
    m = StrokeClassifier(C=C, clip=clip).fit(Xtr, ytr)
    p = np.zeros((len(Xte), len(TYPES)))
    p[:, m.classes_.astype(int)] = m.predict_proba(Xte)
    return p


def outer(st: Strokes, groups: np.ndarray, proba_fn) -> np.ndarray:
    """Held-out probabilities (n, 5): ``proba_fn(train_mask, test_mask)`` per group of ``groups``."""
    P = np.zeros((len(st.y), len(TYPES)))
    for g in np.unique(groups):
        te = groups == g
        P[te] = proba_fn(~te, te)
    return P


def inner_choice(st: Strokes, train: np.ndarray, options: list, proba_fn):
    """The option with the most right calls, leave-one-block-out over the training blocks (nested)."""
    scores = []
    for opt in options:
        right = 0
        for b in np.unique(st.blk[train]):
            te = train & (st.blk == b)
            right += int((proba_fn(opt, train & ~te, te).argmax(1) == st.y[te]).sum())
        scores.append(right)
    return options[int(np.argmax(scores))]


def smoothed(st: Strokes, P: np.ndarray) -> np.ndarray:
    """P smoothed along each session's strokes (time order) with the shipped type_switch."""
    out = P.copy()
    for s in np.unique(st.sess):
        m = st.sess == s
        out[m] = smooth_types(P[m], TYPE_SWITCH)
    return out


def figure(y: np.ndarray, P: np.ndarray) -> str:
    acc, m = type_accuracy(np.array(TYPES)[y], np.array(TYPES)[P.argmax(1)], TYPES)
    per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
    return f"{100 * acc:5.1f} % ({'/'.join(f'{100 * p:.0f}' for p in per)})"


# ---------------------------------------------------------------- variants

def fixed(X: np.ndarray):
    """A variant of one representation X (n, d) and the shipped classifier."""
    return lambda st, tr, te: _fit_proba(X[tr], st.y[tr], X[te])


def nested(options: list, proba_fn, chosen: list):
    """A variant whose option (``proba_fn(opt, tr, te)``) is chosen per outer fold by :func:`inner_choice`."""
    def run(st, tr, te):
        opt = inner_choice(st, tr, options, proba_fn)
        chosen.append(opt)
        return proba_fn(opt, tr, te)
    return run


def augmentation(st: Strokes, chosen: list):
    """Rotation augmentation about the forearm axis, the largest turn chosen nested among :data:`ANGLES`."""
    turns = {A: [s * A * f for f in np.arange(1, COPIES // 2 + 1) / (COPIES // 2) for s in (-1, 1)] for A in ANGLES}
    cache = {a: rotated_features(st, a) for a in sorted({a for v in turns.values() for a in v if a})}

    def proba(A, tr, te):
        if A == 0:
            return _fit_proba(st.F[tr], st.y[tr], st.F[te])
        X = np.vstack([st.F[tr]] + [cache[a][tr] for a in turns[A]])
        return _fit_proba(X, np.tile(st.y[tr], len(turns[A]) + 1), st.F[te])
    return nested(list(ANGLES), proba, chosen)


def turned_windows(W: np.ndarray, angle_deg: float) -> np.ndarray:
    """Windows (n, T, 9) with the watch turned by ``angle_deg`` about its x axis (gyro, force, up rotated)."""
    a = np.radians(angle_deg)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    return np.concatenate([W[..., k:k + 3] @ R.T for k in (0, 3, 6)], axis=-1)


def window_augmentation(st: Strokes, rep, chosen: list):
    """Rotation augmentation of a window representation ``rep(W) → (n, d)``, the largest turn nested."""
    turns = {A: [s * A * f for f in np.arange(1, COPIES // 2 + 1) / (COPIES // 2) for s in (-1, 1)] for A in ANGLES}
    cache = {a: rep(turned_windows(st.W, a)) for a in sorted({a for v in turns.values() for a in v} | {0.0})}

    def proba(A, tr, te):
        X = np.vstack([cache[0.0][tr]] + [cache[a][tr] for a in turns[A]] if A else [cache[0.0][tr]])
        return _fit_proba(X, np.tile(st.y[tr], len(X) // int(tr.sum())), cache[0.0][te])
    return nested(list(ANGLES), proba, chosen)


def ensemble(st: Strokes, X1: np.ndarray, X2: np.ndarray):
    """Geometric mean (equal weights, fixed a priori) of the shipped classifier's probabilities on X1 and X2."""
    def run(st_, tr, te):
        p = np.sqrt(_fit_proba(X1[tr], st.y[tr], X1[te]) * _fit_proba(X2[tr], st.y[tr], X2[te]))
        return p / p.sum(1, keepdims=True)
    return run


def stability(X: np.ndarray, y: np.ndarray, sess: np.ndarray) -> np.ndarray:
    """Per feature of X (n, d): variance of the type means over the mean squared deviation of the session
    means from their type's mean (session means, standardised features)."""
    Z = (X - X.mean(0)) / (X.std(0) + 1e-9)
    ss = np.unique(sess)
    means = np.array([Z[sess == s].mean(0) for s in ss])
    types = np.array([y[sess == s][0] for s in ss])
    tmeans = np.array([means[types == t].mean(0) for t in np.unique(types)])
    within = np.mean((means - tmeans[np.searchsorted(np.unique(types), types)]) ** 2, axis=0)
    return tmeans.var(0) / (within + 1e-9)


def selection(st: Strokes, X: np.ndarray, chosen: list):
    """The top-k session-stable features (:func:`stability` on the training strokes), k and C nested."""
    def proba(opt, tr, te):
        k, C = opt
        keep = np.argsort(-stability(X[tr], st.y[tr], st.sess[tr]))[:k]
        return _fit_proba(X[tr][:, keep], st.y[tr], X[te][:, keep], C=C)
    return nested(list(itertools.product(KS, CS)), proba, chosen)


def nuisance_projection(X: np.ndarray, y: np.ndarray, sess: np.ndarray, r: int):
    """Standardisation (mean, scale, each (d,)) and the projection P (d, d) that removes the ``r`` directions in
    which the session means of the standardised X (n, d) deviate most from their type's mean (nuisance
    attribute projection): what separates sessions of one type, learned on the training strokes only."""
    mu, sd = X.mean(0), X.std(0) + 1e-9
    Z = (X - mu) / sd
    ss = np.unique(sess)
    means = np.array([Z[sess == s].mean(0) for s in ss])
    types = np.array([y[sess == s][0] for s in ss])
    dev = means - np.array([means[types == t].mean(0) for t in types])
    _, _, Vt = np.linalg.svd(dev, full_matrices=False)
    V = Vt[:r].T
    return mu, sd, np.eye(X.shape[1]) - V @ V.T


def projected(st: Strokes, X: np.ndarray, chosen: list, ranks=(0, 1, 2, 4, 8, 12)):
    """The shipped classifier on X with the top-r session-nuisance directions projected out, r nested."""
    def proba(r, tr, te):
        mu, sd, P = nuisance_projection(X[tr], st.y[tr], st.sess[tr], r)
        return _fit_proba(((X[tr] - mu) / sd) @ P, st.y[tr], ((X[te] - mu) / sd) @ P)
    return nested(list(ranks), proba, chosen)


CUT_FEATURES = ["duration", "log_integral", "fill", "peak_at", "n_peaks", "peak_gap", "log_integral2"] + [
    f"sum_{n}{a}" for n in "ab" for a in "xyz"]
"""Shipped type features that depend on where the bout was cut (its start and end), not only on its peak."""


def cut_independent(st: Strokes) -> np.ndarray:
    """The shipped type features with the bout-cut ones replaced by the same over the fixed ±0.5 s window:
    log integral of |ω| and of the force excess, and the integral of each gyro and force component (n, d)."""
    keep = [i for i, f in enumerate(TYPE_FEATURES) if f not in CUT_FEATURES]
    core = st.W[:, HALF - CORE:HALF + CORE + 1, :6]
    dt = 0.02
    g = np.linalg.norm(core[..., :3], axis=-1)
    e = np.maximum(np.linalg.norm(core[..., 3:], axis=-1) - 9.81, 0)
    return np.hstack([st.F[:, keep], np.log(g.sum(1) * dt + 1e-6)[:, None], np.log(e.sum(1) * dt + 1e-6)[:, None],
                      core.sum(1) * dt])


def penalised_discriminant(X: np.ndarray, y: np.ndarray, sess: np.ndarray, lam: float):
    """Standardisation (mean, scale) and the 4 discriminant directions V (d, 4) maximising the between-type
    scatter against the within-type stroke scatter plus ``lam`` times the scatter of the session means about
    their type's mean (a soft penalty on what separates sessions of one type), on standardised X (n, d)."""
    from scipy.linalg import eigh

    mu, sd = X.mean(0), X.std(0) + 1e-9
    Z = (X - mu) / sd
    types = np.unique(y)
    T = np.array([Z[y == t].mean(0) for t in types])
    Sb = np.cov(T.T, bias=True)
    Sw = np.cov((Z - T[np.searchsorted(types, y)]).T, bias=True)
    ss = np.unique(sess)
    M = np.array([Z[sess == s].mean(0) for s in ss])
    ty = np.array([y[sess == s][0] for s in ss])
    Ss = np.cov((M - T[np.searchsorted(types, ty)]).T, bias=True)
    d = X.shape[1]
    _, V = eigh(Sb, Sw + lam * Ss + 1e-3 * np.eye(d))
    return mu, sd, V[:, ::-1][:, :len(types) - 1]


def discriminant(st: Strokes, X: np.ndarray, chosen: list, lams=(0.0, 0.3, 1.0, 3.0, 10.0)):
    """The shipped classifier on the session-penalised discriminant projection of X, ``lam`` nested."""
    def proba(lam, tr, te):
        mu, sd, V = penalised_discriminant(X[tr], st.y[tr], st.sess[tr], lam)
        return _fit_proba(((X[tr] - mu) / sd) @ V, st.y[tr], ((X[te] - mu) / sd) @ V)
    return nested(list(lams), proba, chosen)


def variants(st: Strokes) -> dict:
    """name → factory(chosen) → run(st, train, test) → probabilities (``chosen``: the list a nested variant
    appends its choices to)."""
    W6 = st.W[..., :6]
    frame = forearm_frame(st.W)
    warped = {w: window_stats(time_warped(st.W, w), st.shape) for w in WARPS}
    out = {"shipped": lambda c: fixed(st.F), "window stats": lambda c: fixed(window_stats(W6, st.shape)),
           "gravity/forearm frame": lambda c: fixed(window_stats(frame, st.shape)),
           "gravity/forearm frame, reversal undone": lambda c: fixed(window_stats(forearm_frame(undo_reversal(st.W)),
                                                                                  st.shape)),
           "amplitude-normalised": lambda c: fixed(window_stats(amplitude_normalised(W6), st.shape)),
           "cut-independent shipped": lambda c: fixed(cut_independent(st)),
           "principal frame": lambda c: fixed(window_stats(principal_frame(st.W)[..., :6], st.shape)),
           "principal frame + up": lambda c: fixed(np.hstack([window_stats(principal_frame(st.W)[..., :6], st.shape),
                                                              principal_frame(st.W)[:, HALF, 6:9]])),
           **{f"nuisance projection r {r} fixed (sensitivity)": (lambda r: lambda c: projected(st, st.F, c, (r,)))(r)
              for r in (2, 4, 8)},
           **{f"session-penalised discriminant lam {v:g} fixed (sensitivity)": (
               lambda v: lambda c: discriminant(st, st.F, c, (v,)))(v) for v in (0.0, 1.0, 10.0)},
           **{f"time-warped {w} fixed (sensitivity)": (lambda w: lambda c: fixed(
               window_stats(time_warped(st.W, w), st.shape)))(w) for w in WARPS}}
    for name, make in (("time-warped", lambda c: nested(list(WARPS), lambda w, tr, te: _fit_proba(
                            warped[w][tr], st.y[tr], warped[w][te]), c)),
                       ("rotation augmentation", lambda c: augmentation(st, c)),
                       ("time-warped 2.5 + rotation augmentation", lambda c: window_augmentation(
                           st, lambda W: window_stats(time_warped(W, 2.5), st.shape), c)),
                       ("ensemble shipped × time-warped 2.5", lambda c: ensemble(st, st.F, warped[2.5])),
                       ("invariant selection", lambda c: selection(st, np.hstack([st.F, window_stats(frame, st.shape)
                                                                                   [:, :24]]), c)),
                       ("nuisance projection", lambda c: projected(st, st.F, c)),
                       ("session-penalised discriminant", lambda c: discriminant(st, st.F, c)),
                       ("shipped + time-warped", lambda c: nested(list(WARPS), lambda w, tr, te: _fit_proba(
                           np.hstack([st.F, warped[w][:, :24]])[tr], st.y[tr],
                           np.hstack([st.F, warped[w][:, :24]])[te]), c)),
                       ("time-warped 2.5 + nuisance projection", lambda c: projected(st, warped[2.5], c))):
        out[name] = make
    return out


# ---------------------------------------------------------------- diagnosis

def variance_split(X: np.ndarray, st: Strokes) -> str:
    """Mean η² over the standardised features of X: types, sessions beyond type, blocks; and for how many
    sessions the nearest other session mean is of the same type / of the same block."""
    Z = (X - X.mean(0)) / (X.std(0) + 1e-9)
    eta = lambda g: float(np.mean(sum((g == v).sum() * Z[g == v].mean(0) ** 2 for v in np.unique(g)) / len(Z)))
    e_type, e_sess, e_blk = eta(st.y), eta(st.sess), eta(st.blk)
    ss = np.unique(st.sess)
    M = np.array([Z[st.sess == s].mean(0) for s in ss])
    D = ((M[:, None] - M[None]) ** 2).sum(-1)
    np.fill_diagonal(D, np.inf)
    near = D.argmin(1)
    ty = np.array([st.y[st.sess == s][0] for s in ss])
    bl = np.array([st.blk[st.sess == s][0] for s in ss])
    _, _, P = nuisance_projection(X, st.y, st.sess, 4)
    T = np.array([M[ty == t].mean(0) for t in np.unique(ty)])
    T -= T.mean(0)
    inside = 1 - float(((T @ P) ** 2).sum() / (T ** 2).sum())
    return (f"type {e_type:.2f}, session beyond type {e_sess - e_type:.2f}, block {e_blk:.2f}; nearest session "
            f"mean same type {int((ty[near] == ty).sum())}/26, same block {int((bl[near] == bl).sum())}/26; "
            f"type-mean scatter in the 4 main session-nuisance directions {100 * inside:.0f} % "
            f"(random: {400 / X.shape[1]:.0f} %)")


def phase_and_block_mates(st: Strokes) -> None:
    """Strokes whose peak angular rate points against their session's median direction at the peak (the
    peak on another phase of the swing) and how often the shipped classifier gets them right; and the
    sessions called worse when their block mates are in training (LOSO against LOBO, classifier alone)."""
    fit = lambda tr, te: _fit_proba(st.F[tr], st.y[tr], st.F[te])
    right = {name: outer(st, g, fit).argmax(1) == st.y for name, g in (("LOSO", st.sess), ("LOBO", st.blk))}
    opposite = np.zeros(len(st.y), bool)
    worse, lost = [], 0
    for s in np.unique(st.sess):
        m = st.sess == s
        u = st.W[m, HALF, 0:3] / np.linalg.norm(st.W[m, HALF, 0:3], axis=1, keepdims=True)
        opposite[m] = u @ np.median(u, 0) < 0
        if right["LOBO"][m].mean() - right["LOSO"][m].mean() >= 0.10:
            worse.append(st.names[s])
            lost += int(right["LOBO"][m].sum() - right["LOSO"][m].sum())
    print(f"  peaks on another phase of the swing: {int(opposite.sum())} of {len(st.y)} strokes, right LOSO "
          f"{100 * right['LOSO'][opposite].mean():.0f} % against {100 * right['LOSO'][~opposite].mean():.0f} % for "
          f"the others")
    print(f"  sessions ≥ 10 points worse LOSO than LOBO (block mates in training): {len(worse)} of {len(st.names)}, "
          f"{lost} strokes; better: {sum(right['LOSO'][st.sess == s].mean() - right['LOBO'][st.sess == s].mean() >= 0.1 for s in np.unique(st.sess))}")


def part_diagnosis(st: Strokes) -> None:
    print("== 1. per session (sensor frame; pre / post: peak − start, end − peak of the bout, s)")
    print(f"  {'session':<40} {'type':<13} {'Hz':>5} {'gaps':>4} {'n':>3} {'peak|w|':>7} {'dur':>5} {'pre':>5} "
          f"{'post':>5} {'fx@pk':>6} {'w.up@pk':>7}  up@peak (x y z)")
    for s, name in enumerate(st.names):
        m = st.sess == s
        t, ref = st.signals[s].t, st.bouts[s]
        w, f, u = st.W[m, HALF, 0:3], st.W[m, HALF, 3:6], st.W[m, HALF, 6:9]
        up = np.median(u, 0)
        print(f"  {name:<40} {TYPES[st.y[m][0]]:<13} {1 / np.median(np.diff(t)):5.1f} {int((np.diff(t) > 0.03).sum()):4d} "
              f"{int(m.sum()):3d} {np.median(np.linalg.norm(w, axis=1)):7.1f} "
              f"{np.median(ref.t_end - ref.t_start):5.2f} {np.median(ref.hit_time - ref.t_start):5.2f} "
              f"{np.median(ref.t_end - ref.hit_time):5.2f} {np.median(f[:, 0]):6.1f} {np.median((w * u).sum(1)):7.1f}  "
              + " ".join(f"{c:+.2f}" for c in up))
    phase_and_block_mates(st)
    W6 = st.W[..., :6]
    print("== variance of the standardised features (η², mean over features)")
    for name, X in (("shipped type features", st.F), ("window stats, sensor frame", window_stats(W6, st.shape)),
                    ("gravity/forearm frame", window_stats(forearm_frame(st.W), st.shape)),
                    ("amplitude-normalised", window_stats(amplitude_normalised(W6), st.shape)),
                    ("time-warped (2.5 half-widths)", window_stats(time_warped(st.W, 2.5), st.shape))):
        print(f"  {name:<32} {variance_split(X, st)}")


def part_variants(st: Strokes, only=None) -> None:
    print("== 2. variants (overall (block/flip_left/flip_right/topspin_left/topspin_right))")
    print(f"  {'variant':<40} {'LOSO alone':<24} {'LOSO smoothed':<24} {'LOBO alone':<24} {'LOBO smoothed':<24}")
    for name, make in variants(st).items():
        if only and name not in only:
            continue
        chosen = []
        run = make(chosen)
        cells, picks = [], []
        for groups in (st.sess, st.blk):
            P = outer(st, groups, lambda tr, te: run(st, tr, te))
            cells += [figure(st.y, P), figure(st.y, smoothed(st, P))]
            if chosen:
                picks.append(", ".join(f"{v} ×{chosen.count(v)}" for v in sorted(set(chosen), key=str)))
                chosen.clear()
        print(f"  {name:<40} " + " ".join(f"{c:<24}" for c in cells), flush=True)
        if picks:
            print(f"    nested choices: LOSO {picks[0]}; LOBO {picks[1]}")


def load_strokes() -> Strokes | None:
    """:class:`Strokes` of the labelled sessions (after printing their count), or None when
    ../shared/data/applewatch-sessions is not present."""
    sessions = labelled_sessions()
    if sessions is None:
        return None
    st = Strokes(sessions)
    print(f"{len(st.y)} strokes of {len(st.names)} stroke sessions, {len(np.unique(st.blk))} recording blocks")
    return st


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", type=int, choices=(1, 2), help="one part only")
    parser.add_argument("--variants", help="comma-separated variant names (part 2)")
    args = parser.parse_args(argv)
    st = load_strokes()
    if st is None:
        return 0
    if args.part in (None, 1):
        part_diagnosis(st)
    if args.part in (None, 2):
        part_variants(st, args.variants.split(",") if args.variants else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
