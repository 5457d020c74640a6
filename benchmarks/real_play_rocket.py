"""Benchmark: stroke type from the raw per-stroke IMU windows by MiniRocket features (issue 20, sixth session).

Per stroke of the 26 stroke sessions of ../shared/data/applewatch-sessions (the refined bouts, as
benchmarks/real_play_types.py), a ±0.8 s window around the peak (81 samples at 50 Hz) of

- ``sensor``: gyro and specific force in the watch frame (6 channels, rad/s and m/s²);
- ``invariant``: ``|ω|``, ``|f|``, ``ω·u``, ``f·u`` (u the up direction of the gait check's complementary
  filter, :func:`segment.gait.gravity_up`): no placement or turn of the watch on the wrist changes them;
- ``sensor+invariant``: both (10 channels);

goes through :class:`segment.minirocket.MiniRocket` (84 fixed kernels × dilations, biases from
quantiles of the training strokes' convolutions, PPV features) and a ridge classifier (±1 targets,
standardised features). Optional augmentation of the training strokes (``--augment``): one copy
time-warped about the peak (factor 0.85–1.15) and scaled in amplitude (0.85–1.15), and for the channel
sets with sensor channels one copy with the watch turned 180° about its face normal (x, y of gyro,
force and up negated; it leaves the invariant channels unchanged).

Protocol, as benchmarks/real_play.py: leave-one-session-out (LOSO) and leave-one-block-out (LOBO).
Nothing is chosen on the held-out strokes:

- the transform (its biases, its channel scales) is fitted on the strokes *outside the held-out
  session's recording block* for both protocols (for LOSO that excludes more than needed, unlabelled);
- the ridge strength is chosen among :data:`ALPHAS` by leave-one-block-out over the training blocks
  (nested); so is the temperature that turns the ridge scores into probabilities (log-likelihood of
  the inner held-out scores);
- ``ensemble``: the geometric mean (equal weights, fixed a priori) of those probabilities and the
  shipped classifier's (:data:`segment.train.TYPE_FEATURES`, C 1, clip 2, fitted on the same
  training strokes).

Printed, for each: overall and per type accuracy, the classifier alone and smoothed along each
session's strokes with the shipped ``type_switch`` (:func:`segment.type_context.smooth_types`), and
the confusion matrices of the smoothed calls; the shipped classifier on the same folds beside it.

Usage: ``python benchmarks/real_play_rocket.py [--channels sensor|invariant|sensor+invariant]
[--augment] [--features N] [--lobo-only]`` (about 12 minutes a setting on a loaded 2-core machine;
``--features`` is what is asked for: 4 200 gives 3 444 features for these 81-sample windows).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_play import TYPES, labelled_sessions  # noqa: E402  (also sets the thread variables)
from real_play_types import HALF, stroke_windows  # noqa: E402

import numpy as np  # noqa: E402

from segment.minirocket import MiniRocket  # noqa: E402
from segment.stroke_model import type_accuracy  # noqa: E402
from segment.stroke_types import StrokeClassifier  # noqa: E402
from segment.train import TYPE_C, TYPE_CLIP, TYPE_SWITCH  # noqa: E402
from segment.type_context import smooth_types  # noqa: E402

ALPHAS = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
"""Ridge strengths searched (times the number of features, of standardised features)."""
TEMPERATURES = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
"""Scales of the ridge scores searched for the softmax probabilities."""


def channels(W: np.ndarray, kind: str) -> np.ndarray:
    """Channels (n, c, T) of windows W (n, T, 9: gyro rad/s, force m/s², up; sensor frame)."""
    w, f = W[..., 0:3], W[..., 3:6]
    u = W[..., 6:9] / np.linalg.norm(W[..., 6:9], axis=-1, keepdims=True)
    sensor = [w[..., i] for i in range(3)] + [f[..., i] for i in range(3)]
    invariant = [np.linalg.norm(w, axis=-1), np.linalg.norm(f, axis=-1), (w * u).sum(-1), (f * u).sum(-1)]
    return np.stack({"sensor": sensor, "invariant": invariant, "sensor+invariant": sensor + invariant}[kind], axis=1)


def augment(W: np.ndarray, turn: bool, seed: int = 0) -> np.ndarray:
    """Augmented copies of windows W (n, T, 9): one time-warped about the peak and scaled in amplitude,
    and with ``turn`` one with the watch turned 180° about its face normal ((n or 2n, T, 9))."""
    rng = np.random.default_rng(seed)
    n, T = W.shape[:2]
    c = (T - 1) / 2
    grid = c + (np.arange(T)[None, :] - c) * rng.uniform(0.85, 1.15, n)[:, None]
    i0 = np.clip(np.floor(grid).astype(int), 0, T - 2)
    fr = np.clip(grid - i0, 0.0, 1.0)[..., None]
    rows = np.arange(n)[:, None]
    warped = W[rows, i0] * (1 - fr) + W[rows, i0 + 1] * fr
    warped[..., :6] *= rng.uniform(0.85, 1.15, n)[:, None, None]
    if not turn:
        return warped
    turned = W.copy()
    turned[..., [0, 1, 3, 4, 6, 7]] *= -1.0
    return np.concatenate([warped, turned])


def _onehot(y: np.ndarray) -> np.ndarray:
    Y = -np.ones((len(y), len(TYPES)))
    Y[np.arange(len(y)), y] = 1.0
    return Y


def gram_ridge(K: np.ndarray, y: np.ndarray, Kte: np.ndarray, alphas, d: int) -> dict:
    """Ridge scores {alpha: (m, 5)} from the training Gram matrix K (n, n) and Kte (m, n), in the dual."""
    w, V = np.linalg.eigh(K)
    Y = _onehot(y)
    ym = Y.mean(0)
    VY = V.T @ (Y - ym)
    return {a: Kte @ (V @ (VY / (np.maximum(w, 0.0) + a * d)[:, None])) + ym for a in alphas}


def softmax(S: np.ndarray) -> np.ndarray:
    e = np.exp(S - S.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def nested_ridge(K, y, Kte, groups, original, d: int):
    """Test scores (m, 5), the chosen alpha and temperature: both by leave-one-group-out over ``groups``
    of the training rows (accuracy for alpha, log-likelihood of the held-out scores for the temperature;
    scored on the ``original`` rows, not the augmented copies)."""
    right = {a: 0 for a in ALPHAS}
    held = {a: [] for a in ALPHAS}
    for g in np.unique(groups):
        tr, te = np.flatnonzero(groups != g), np.flatnonzero((groups == g) & original)
        for a, s in gram_ridge(K[np.ix_(tr, tr)], y[tr], K[np.ix_(te, tr)], ALPHAS, d).items():
            right[a] += int((s.argmax(1) == y[te]).sum())
            held[a].append((s, y[te]))
    alpha = max(ALPHAS, key=lambda a: right[a])
    S = np.concatenate([s for s, _ in held[alpha]])
    Y = np.concatenate([t for _, t in held[alpha]])
    loglik = [np.log(softmax(tau * S)[np.arange(len(Y)), Y] + 1e-12).sum() for tau in TEMPERATURES]
    tau = TEMPERATURES[int(np.argmax(loglik))]
    return gram_ridge(K, y, Kte, (alpha,), d)[alpha], alpha, tau


def block_features(W, kind: str, blk: np.ndarray, block: str, aug: bool, n_features: int):
    """MiniRocket features fitted without ``block``: (Z of every stroke (n, p), Z of the augmented copies of
    every stroke (2n, p) or None), standardised by the training strokes."""
    train = blk != block
    rocket = MiniRocket(n_features=n_features).fit(channels(W[train], kind))
    Z = rocket.transform(channels(W, kind))
    Za = rocket.transform(channels(augment(W, kind != "invariant"), kind)) if aug else None
    mu, sd = Z[train].mean(0), Z[train].std(0)
    sd[sd < 1e-9] = 1.0
    return (Z - mu) / sd, None if Za is None else (Za - mu) / sd


def evaluate(W, F, y, sess, blk, kind: str, aug: bool, n_features: int, loso: bool = True) -> dict:
    """Held-out probabilities (n, 5) of the rocket, the shipped classifier and the ensemble per protocol."""
    out = {p: {m: np.zeros((len(y), len(TYPES))) for m in ("rocket", "shipped", "ensemble")} for p in ("LOSO", "LOBO")}
    chosen = {"LOSO": [], "LOBO": []}
    for block in np.unique(blk):
        Z, Za = block_features(W, kind, blk, block, aug, n_features)
        rows = Z if Za is None else np.vstack([Z, Za])
        K = rows @ rows.T
        copies = len(rows) // len(y)
        ya, ga = np.tile(y, copies), np.tile(blk, copies)
        original = np.arange(len(ya)) < len(y)
        protocols = (("LOBO", [blk == block]), ("LOSO", [sess == s for s in np.unique(sess[blk == block])]))
        for proto, tests in protocols[:2 if loso else 1]:
            for te in tests:
                train = np.flatnonzero(np.tile(~te, copies))
                S, alpha, tau = nested_ridge(K[np.ix_(train, train)], ya[train], K[np.ix_(np.flatnonzero(te), train)],
                                             ga[train], original[train], Z.shape[1])
                p_rocket = softmax(tau * S)
                p_ship = StrokeClassifier(C=TYPE_C, clip=TYPE_CLIP).fit(F[~te], y[~te]).predict_proba(F[te])
                ens = np.sqrt(p_rocket * p_ship)
                out[proto]["rocket"][te] = p_rocket
                out[proto]["shipped"][te] = p_ship
                out[proto]["ensemble"][te] = ens / ens.sum(1, keepdims=True)
                chosen[proto].append((alpha, tau))
        print(f"  block {block} done", flush=True)
    return out, chosen


def smoothed(p: np.ndarray, sess: np.ndarray) -> np.ndarray:
    """Probabilities smoothed along each session's strokes (time order) with the shipped switch."""
    out = p.copy()
    for s in np.unique(sess):
        m = sess == s
        out[m] = smooth_types(p[m], TYPE_SWITCH)
    return out


def report(label: str, y: np.ndarray, p: np.ndarray, matrix: bool = False) -> None:
    acc, m = type_accuracy(np.array(TYPES)[y], np.array(TYPES)[p.argmax(1)], TYPES)
    per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
    print(f"  {label:<44} {100 * acc:5.1f} % | " + " ".join(f"{c} {100 * q:3.0f}" for c, q in zip(TYPES, per))
          + ("  " + " ".join(" ".join(f"{v:d}" for v in line).join("[]") for line in m) if matrix else ""), flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channels", default="invariant", choices=("sensor", "invariant", "sensor+invariant"))
    parser.add_argument("--augment", action="store_true", help="train on two augmented copies of every stroke too")
    parser.add_argument("--features", type=int, default=4200, help="MiniRocket features (about)")
    parser.add_argument("--lobo-only", action="store_true", help="leave-one-block-out only (6 folds, not 32)")
    args = parser.parse_args(argv)
    sessions = labelled_sessions()
    if sessions is None:
        return 0
    start = time.time()
    W, F, y, sess, blk, names = stroke_windows(sessions)
    print(f"{len(y)} strokes of {len(names)} stroke sessions; channels {args.channels}, augment {args.augment}, "
          f"±{HALF} samples, about {args.features} features", flush=True)
    out, chosen = evaluate(W, F, y, sess, blk, args.channels, args.augment, args.features, not args.lobo_only)
    for proto in ("LOBO",) if args.lobo_only else ("LOSO", "LOBO"):
        print(f"== {proto} (alpha, temperature chosen per outer fold: "
              + ", ".join(f"{a:g}/{t:g}" for a, t in chosen[proto]) + ")")
        for name, p in out[proto].items():
            report(f"{name}, alone", y, p)
            report(f"{name}, smoothed (switch {TYPE_SWITCH})", y, smoothed(p, sess), matrix=True)
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
