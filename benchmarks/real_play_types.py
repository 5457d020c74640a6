"""Study: stroke-type representations tried in the fourth session of issue 20 (none beat the shipped model).

Not a benchmark of the shipped model (``benchmarks/real_play.py`` is) but the measurements behind the
"fourth look" of data/models/README.md, on the 26 stroke sessions of ../shared/data/applewatch-sessions,
per stroke (the refined bouts' peaks), both protocols: leave-one-session-out (LOSO) and
leave-one-block-out (LOBO: every session of the held-out session's recording block leaves training).

1. **MiniRocket-style features on rotation-invariant channels.** Gravity ``u`` (unit, sensor frame)
   from the gait check's complementary filter (:func:`segment.gait.gravity_up`); per sample over ±0.8 s
   of the peak (81 samples): ``|ω|``, ``|f|``, ``ω·u``, ``f·u``, the horizontal magnitudes of ω and f,
   ``ω·f`` and ``(ω×f)·u`` (f in g). None changes with how the watch sits on the wrist (any rotation of
   the sensor frame). The 84 MiniRocket kernels (length 9, weights −1 with three 2s), dilations 1, 2, 4,
   8, per channel; features: the proportion of positive values at three biases (the 25/50/75 %
   quantiles of the kernel's output on 200 training strokes) and the maximum (10 752 features),
   standardised, ridge classifier at four strengths (``alpha · d``). The biases of every fold are fitted
   without the held-out session's whole block.
2. **Scalar features** with the shipped classifier (:class:`segment.stroke_types.StrokeClassifier`):
   the shipped type features; the invariant channels' window statistics (mean, std, min, max, at-peak,
   thirds' means); both; sensor-frame window statistics with the watch's reversal along the forearm
   undone per stroke (force x < 0 at the peak: x and y of gyro and force negated, no labels used); and
   the shipped features standardised over each held-out block's own strokes (test-time normalisation
   over a day; over a session it removes the type, README); the shipped features standardised by the
   training strokes and clipped to ±2 or ±3 (a linear model then cannot extrapolate far outside the
   training range, as it does for the reversed watch of flip_right 19:40, part 3), at C 0.1 and 1, and
   both chosen by leave-one-block-out nested inside leave-one-block-out (the shipped setting's choice).
3. **Why flip_right is called block**: per session, what the shipped classifier's block − flip_right
   score is made of (mean standardised feature × coefficient difference), against the training medians.

4. **Other estimators and features of the stroke in its context** (issue 20, fifth session): extra
   trees and a random forest (300 trees, class-balanced, leaves ≥ 3), gradient boosting
   (histogram, class-balanced) on the shipped type features; and the shipped classifier and extra
   trees with context features added: the up direction (:func:`segment.gait.gravity_up`, sensor
   frame) at the peak and 0.4 / 0.8 s before and after it (the wrist's pronation against gravity),
   the share of the angular rate about the forearm axis (watch x) and its log ratio to the force
   excess energy over ±0.3 s, the angular rate along gravity, the mean gyro, force and ``|ω|`` of
   the backswing (−1.0 … −0.3 s) and the follow-through (+0.3 … +1.0 s), the bout's duration and the
   gap to the previous stroke relative to the session's median interval (tempo).

Usage: ``python benchmarks/real_play_types.py [--part 1|2|3|4]`` (part 1: ~15 min on a loaded 2-core machine).
"""
from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_play import TYPES, labelled_sessions, recording_block  # noqa: E402  (also sets the thread variables)

import numpy as np  # noqa: E402

from segment.gait import gravity_up  # noqa: E402
from segment.minirocket import KERNELS  # noqa: E402  (the 84 MiniRocket kernels, 9 taps)
from segment.rhythm import refine_bouts  # noqa: E402
from segment.stroke_model import NON_STROKE, type_accuracy  # noqa: E402
from segment.stroke_types import StrokeClassifier  # noqa: E402
from segment.train import TYPE_C as TYPE_C_SHIPPED, TYPE_CLIP, TYPE_FEATURES  # noqa: E402

TYPE_C = 0.1
"""The type classifier's strength of the model these figures were measured against (before clipping,
issue 20 fourth session; the shipped model now uses segment.train.TYPE_C and TYPE_CLIP)."""

HALF = 40
"""Half-width (samples, 0.8 s at 50 Hz) of the window around each stroke's peak."""
DILATIONS = (1, 2, 4, 8)
QUANTILES = (0.25, 0.5, 0.75)
G = 9.81


def stroke_windows(sessions: list):
    """Per stroke of every stroke session: windows (n, 81, 9: gyro, force, up; sensor frame), the shipped
    type features (n, d), labels (n,) as TYPES indices, session index and block (n,), session names."""
    W, F, y, sess, blk, names = [], [], [], [], [], []
    for name, _, sig, bouts, feat, lab in sessions:
        if lab[0] == NON_STROKE:
            continue
        hit = np.searchsorted(sig.t, refine_bouts(sig.t, sig.activity, bouts)["hit_time"].to_numpy(float))
        v = np.hstack([sig.vectors, gravity_up(sig.t, sig.vectors[:, :3], sig.vectors[:, 3:])])
        W.append(np.pad(v, ((HALF, HALF), (0, 0)), mode="edge")[hit[:, None] + np.arange(2 * HALF + 1)])
        F.append(feat[TYPE_FEATURES].to_numpy(float))
        y += [TYPES.index(c) for c in lab]
        sess += [len(names)] * len(lab)
        blk += [recording_block(name)] * len(lab)
        names.append(name)
    return np.concatenate(W), np.concatenate(F), np.array(y), np.array(sess), np.array(blk), names


def invariant_channels(W: np.ndarray) -> np.ndarray:
    """The 8 rotation-invariant channels (n, 8, T) of windows W (n, T, 9) (rad/s, g, rad/s·g)."""
    w, f, u = W[..., 0:3], W[..., 3:6] / G, W[..., 6:9]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    nw, nf = np.linalg.norm(w, axis=-1), np.linalg.norm(f, axis=-1)
    wv, fv = (w * u).sum(-1), (f * u).sum(-1)
    return np.stack([nw, nf, wv, fv, np.sqrt(np.maximum(nw ** 2 - wv ** 2, 0)),
                     np.sqrt(np.maximum(nf ** 2 - fv ** 2, 0)), (w * f).sum(-1), (np.cross(w, f) * u).sum(-1)], axis=1)


def _convolve(x: np.ndarray, dilation: int) -> np.ndarray:
    """All 84 kernels at one dilation over x (n, T), edge-padded: (n, 84, T)."""
    taps = np.arange(x.shape[1])[:, None] + dilation * np.arange(9)[None, :]
    padded = np.pad(x, ((0, 0), (4 * dilation, 4 * dilation)), mode="edge")
    return np.einsum("ntk,jk->njt", padded[:, taps], KERNELS)


def minirocket(C: np.ndarray, train: np.ndarray, seed: int = 0) -> np.ndarray:
    """MiniRocket-style features (n, channels · dilations · 84 · 4) of channels C (n, c, T), biases from
    200 strokes of ``train`` (bool mask)."""
    pick = np.random.default_rng(seed).choice(np.flatnonzero(train), size=min(200, int(train.sum())), replace=False)
    out = []
    for c, d in itertools.product(range(C.shape[1]), DILATIONS):
        bias = np.quantile(_convolve(C[pick, c], d).transpose(1, 0, 2).reshape(84, -1), QUANTILES, axis=1).T
        o = _convolve(C[:, c], d)
        out += [(o[:, :, None, :] > bias[None, :, :, None]).mean(-1).reshape(len(C), -1), o.max(-1)]
    return np.hstack(out).astype(np.float32)


def ridge_predict(Ztr, ytr, Zte, alphas) -> dict:
    """Ridge classifier (±1 targets, standardised features, strength ``alpha · d``) for several alphas at
    once, in the dual (n ≪ d): {alpha: predicted indices (m,)}."""
    mu, sd = Ztr.mean(0), Ztr.std(0)
    sd[sd < 1e-9] = 1.0
    A, B = (Ztr - mu) / sd, (Zte - mu) / sd
    Y = -np.ones((len(ytr), len(TYPES)))
    Y[np.arange(len(ytr)), ytr] = 1.0
    ym = Y.mean(0)
    w, V = np.linalg.eigh((A @ A.T).astype(np.float64))
    VY, Kte = V.T @ (Y - ym), B @ A.T
    return {a: np.argmax(Kte @ (V @ (VY / (w + a * A.shape[1])[:, None])) + ym, axis=1) for a in alphas}


def report(label: str, y: np.ndarray, pred: np.ndarray) -> None:
    acc, m = type_accuracy(np.array(TYPES)[y], np.array(TYPES)[pred], TYPES)
    per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
    print(f"  {label:<58} {100 * acc:5.1f} % | " + " ".join(f"{c} {100 * p:3.0f}" for c, p in zip(TYPES, per)),
          flush=True)


def part_rocket(W, y, sess, blk) -> None:
    print("== 1. MiniRocket-style features of the rotation-invariant channels, ridge (overall | per type)")
    C = invariant_channels(W).astype(np.float32)
    Z = {b: minirocket(C, blk != b) for b in np.unique(blk)}
    alphas = (0.01, 0.1, 1.0, 10.0)
    for proto, groups in (("LOSO", sess), ("LOBO", blk)):
        pred = {a: np.zeros(len(y), int) for a in alphas}
        for g in np.unique(groups):
            te = groups == g
            for a, p in ridge_predict(Z[blk[te][0]][~te], y[~te], Z[blk[te][0]][te], alphas).items():
                pred[a][te] = p
        for a in alphas:
            report(f"{proto}, alpha {a:g}", y, pred[a])


def _predict(F, y, groups, C=TYPE_C, clip=None) -> np.ndarray:
    """Held-out predictions (n,) of the shipped classifier per group; ``clip``: standardise by the
    training strokes and clip to ±clip first (no linear extrapolation beyond the training range)."""
    pred = np.zeros(len(y), int)
    for g in np.unique(groups):
        te = groups == g
        X = F if clip is None else np.clip((F - F[~te].mean(0)) / (F[~te].std(0) + 1e-9), -clip, clip)
        pred[te] = StrokeClassifier(C=C).fit(X[~te], y[~te]).predict(X[te])
    return pred


def part_scalar(W, F, y, sess, blk) -> None:
    print("== 2. scalar features, the shipped classifier (C 0.1)")
    C = invariant_channels(W)
    thirds = [C[:, :, a:a + 27].mean(2) for a in (0, 27, 54)]
    inv = np.hstack([C.mean(2), C.std(2), C.min(2), C.max(2), C[:, :, HALF]] + thirds)
    rev = np.median(W[:, HALF - 5:HALF + 6, 3], axis=1) < 0
    Wu = W.copy()
    Wu[np.ix_(rev, np.arange(W.shape[1]), [0, 1, 3, 4, 6, 7])] *= -1
    core = Wu[:, HALF // 2:HALF * 3 // 2 + 1, :6]
    unrev = np.hstack([core.min(1), core.max(1), core.std(1), core.mean(1), Wu[:, HALF]])
    print(f"  strokes with the watch reversed along the forearm (force x < 0 at the peak): {int(rev.sum())}")
    own = F.copy()
    for b in np.unique(blk):
        m = blk == b
        own[m] = (F[m] - F[m].mean(0)) / (F[m].std(0) + 1e-9)
    for name, X in (("shipped type features", F), ("invariant-channel statistics", inv),
                    ("shipped + invariant", np.hstack([F, inv])), ("sensor statistics, reversal undone", unrev),
                    ("shipped + reversal undone + invariant", np.hstack([F, unrev, inv]))):
        for proto, groups in (("LOSO", sess), ("LOBO", blk)):
            report(f"{name}, {proto}", y, _predict(X, y, groups))
    report("shipped, standardised over each held-out block, LOBO", y, _predict(own, y, blk))
    for C, clip in itertools.product((TYPE_C, 1.0), (2.0, 3.0)):
        for proto, groups in (("LOSO", sess), ("LOBO", blk)):
            report(f"shipped, clipped to ±{clip:g}, C {C:g}, {proto}", y, _predict(F, y, groups, C, clip))
    nested_clip(F, y, blk)


def nested_clip(F, y, blk) -> None:
    """Leave-one-block-out with C and the clip chosen by an inner leave-one-block-out on the training blocks."""
    options = list(itertools.product((TYPE_C, 1.0), (None, 2.0, 3.0)))
    pred, chosen = np.zeros(len(y), int), []
    for b in np.unique(blk):
        train = blk != b
        inner = [int((_predict(F[train], y[train], blk[train], C, clip) == y[train]).sum()) for C, clip in options]
        C, clip = options[int(np.argmax(inner))]
        chosen.append(f"C {C:g} clip {clip}")
        X = F if clip is None else np.clip((F - F[train].mean(0)) / (F[train].std(0) + 1e-9), -clip, clip)
        pred[~train] = StrokeClassifier(C=C).fit(X[train], y[train]).predict(X[~train])
    report("C and clip chosen by nested leave-one-block-out, LOBO", y, pred)
    print(f"  chosen per outer fold: {'; '.join(chosen)}")


def part_flip_right(F, y, sess, names) -> None:
    print("== 3. flip_right called block: the largest terms of the block − flip_right score (shipped classifier)")
    for s in [i for i, n in enumerate(names) if "flip_right" in n]:
        te = sess == s
        m = StrokeClassifier(C=TYPE_C).fit(F[~te], y[~te])
        Z = (F[te] - m.mean_) / m.scale_
        diff = m.coef_[0] - m.coef_[2]
        terms = (Z * diff).mean(0)
        share = float(np.mean(m.predict(F[te]) == 0))
        print(f"  {names[s]}: {100 * share:.0f} % called block, mean score "
              f"{float((Z @ diff).mean() + m.intercept_[0] - m.intercept_[2]):+.2f}")
        for k in np.argsort(-terms)[:4]:
            print(f"    {TYPE_FEATURES[k]:<14} {terms[k]:+.2f}: session median {np.median(F[te, k]):+8.2f}, training "
                  f"block {np.median(F[~te & (y == 0), k]):+8.2f}, flip_right {np.median(F[~te & (y == 2), k]):+8.2f}")


def context_features(W: np.ndarray, hits: list) -> np.ndarray:
    """Part 4's features of the stroke in its context (n, 40) from windows W (n, 81, 9) and per session the
    hit times (s) of its strokes (tempo)."""
    w, f = W[..., 0:3], W[..., 3:6]
    u = W[..., 6:9] / np.linalg.norm(W[..., 6:9], axis=-1, keepdims=True)
    core = slice(HALF - 15, HALF + 16)
    nw = np.linalg.norm(w[:, core], axis=2)
    about_x = np.abs(w[:, core, 0]).sum(1)
    excess = ((np.linalg.norm(f[:, core], axis=2) - G) ** 2).sum(1)
    wv = (w[:, core] * u[:, core]).sum(2)
    cols = [u[:, HALF + k] for k in (0, -20, -40, 20, 40)]
    cols += [np.column_stack([about_x / (nw.sum(1) + 1e-9), np.log(about_x + 1e-3) - np.log(excess + 1e-3),
                              wv[:, 15], wv.mean(1), 0.02 * w[:, core, 0].sum(1)])]
    for part in (slice(HALF - 50 + 10, HALF - 15), slice(HALF + 15, HALF + 41)):   # the window ends at ±0.8 s
        cols += [w[:, part].mean(1), f[:, part].mean(1), np.linalg.norm(w[:, part], axis=2).mean(1)[:, None]]
    tempo = []
    for h in hits:
        med = float(np.median(np.diff(h))) if len(h) > 2 else 1.0
        tempo.append(np.column_stack([np.full(len(h), np.nan), np.diff(h, prepend=h[0] - med) / med]))
    cols.append(np.concatenate(tempo)[:, 1:].clip(0, 3))
    return np.hstack(cols)


def part_estimators(W, F, y, sess, blk, hits) -> None:
    from sklearn.ensemble import ExtraTreesClassifier, HistGradientBoostingClassifier, RandomForestClassifier

    print("== 4. other estimators; features of the stroke in its context")
    trees = dict(n_estimators=300, class_weight="balanced", min_samples_leaf=3, n_jobs=1, random_state=0)
    makers = {"extra trees": lambda: ExtraTreesClassifier(**trees), "random forest": lambda: RandomForestClassifier(**trees),
              "gradient boosting": lambda: HistGradientBoostingClassifier(max_iter=100, max_leaf_nodes=15,
                                                                          class_weight="balanced", random_state=0),
              "shipped classifier": lambda: StrokeClassifier(C=TYPE_C_SHIPPED, clip=TYPE_CLIP)}
    ctx = np.hstack([F, context_features(W, hits)])
    for (name, make), (fname, X) in itertools.product(makers.items(), (("type features", F), ("+ context", ctx))):
        if name in ("random forest", "gradient boosting") and fname != "type features":
            continue
        for proto, groups in (("LOSO", sess), ("LOBO", blk)):
            if name == "gradient boosting" and proto == "LOSO":
                continue                                     # 26 boosted fits: too slow for a shared machine
            pred = np.zeros(len(y), int)
            for g in np.unique(groups):
                te = groups == g
                pred[te] = make().fit(X[~te], y[~te]).predict(X[te])
            report(f"{name}, {fname}, {proto}", y, pred)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", type=int, choices=(1, 2, 3, 4), help="one part only")
    args = parser.parse_args(argv)
    sessions = labelled_sessions()
    if sessions is None:
        return 0
    W, F, y, sess, blk, names = stroke_windows(sessions)
    print(f"{len(y)} strokes of {len(names)} stroke sessions, {len(np.unique(blk))} recording blocks")
    if args.part in (None, 3):
        part_flip_right(F, y, sess, names)
    if args.part in (None, 2):
        part_scalar(W, F, y, sess, blk)
    if args.part in (None, 1):
        part_rocket(W, y, sess, blk)
    if args.part in (None, 4):
        hits = [refine_bouts(s[2].t, s[2].activity, s[3])["hit_time"].to_numpy(float) for s in sessions
                if s[5][0] != NON_STROKE]
        part_estimators(W, F, y, sess, blk, hits)
    return 0


if __name__ == "__main__":
    sys.exit(main())
