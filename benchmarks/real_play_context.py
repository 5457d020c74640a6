"""Benchmark: stroke types in context — the sticky hidden-Markov smoothing along a session's strokes (issue 20).

On the 26 stroke sessions of ../shared/data/applewatch-sessions, per stroke (the refined bouts, as in
``benchmarks/real_play_types.py``), both protocols: leave-one-session-out (LOSO) and
leave-one-block-out (LOBO). For every outer fold:

1. the shipped type classifier (:func:`segment.train.fit_stroke_model` settings) is trained on the
   training sessions and gives the held-out strokes' probabilities (the *raw* call);
2. the switch probability of :func:`segment.type_context.smooth_types` is chosen on the training
   sessions alone (nested): their out-of-fold probabilities (inner leave-one-block-out) are cut into
   *synthetic mixed-type sequences* — runs of consecutive strokes of one session, each run from a
   session of another type than the run before, run lengths geometric with means
   :data:`DESIGN_RUNS` (the stated assumption: players keep a type for 3 to 30 strokes) — and the
   value of :data:`GRID` with the highest mean per-stroke accuracy over them wins. The real sessions
   (one type each) are never the objective: that would reward assuming one type per session;
3. the held-out sessions' strokes are smoothed, session by session, with the chosen value.

Printed: per-stroke accuracy with and without the smoothing on the real sessions (overall and per
type), the values chosen per fold, and on synthetic mixed sequences built from the outer
out-of-fold probabilities (mean runs 1–50 strokes) the accuracy raw and smoothed and the accuracy on
the strokes just after a switch (the first two of each run), which the smoothing could erase.

Usage: ``python benchmarks/real_play_context.py`` (~10 min on a loaded 2-core machine).
"""
from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_play import TYPES, labelled_sessions, recording_block  # noqa: E402  (also sets the thread variables)

import numpy as np  # noqa: E402

from segment.stroke_model import NON_STROKE  # noqa: E402
from segment.stroke_types import StrokeClassifier  # noqa: E402
from segment.train import TYPE_C, TYPE_CLIP, TYPE_FEATURES, TYPE_SWITCH  # noqa: E402
from segment.type_context import smooth_types  # noqa: E402

GRID = (0.8, 0.5, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01)
"""Switch probabilities searched; 0.8 = (K − 1) / K with K = 5 types is no smoothing at all."""
DESIGN_RUNS = (3, 10, 30)
"""Mean run lengths (strokes) of the synthetic mixed sequences the switch probability is chosen on."""
TEST_RUNS = (1, 2, 3, 5, 10, 20, 50)
"""Mean run lengths of the synthetic mixed sequences the chosen smoothing is checked on."""


def stroke_table(sessions: list):
    """Type features (n, d), labels (n,) as TYPES indices, session index (n,), block (n,) of the stroke sessions."""
    F, y, sess, blk = [], [], [], []
    for i, (name, _, _, _, feat, lab) in enumerate(s for s in sessions if s[5][0] != NON_STROKE):
        F.append(feat[TYPE_FEATURES].to_numpy(float))
        y += [TYPES.index(c) for c in lab]
        sess += [i] * len(lab)
        blk += [recording_block(name)] * len(lab)
    return np.concatenate(F), np.array(y), np.array(sess), np.array(blk)


def fit_predict(F, y, train, test) -> np.ndarray:
    """Probabilities (m, 5) of the ``test`` strokes by the shipped type classifier fitted on ``train`` (masks)."""
    m = StrokeClassifier(C=TYPE_C, clip=TYPE_CLIP).fit(F[train], y[train])
    P = np.zeros((int(test.sum()), len(TYPES)))
    P[:, m.classes_] = m.predict_proba(F[test])
    return P


def smooth_by_session(P, sess, switch) -> np.ndarray:
    """Each session's strokes smoothed along their time order (``switch`` None: unchanged)."""
    if switch is None:
        return P
    out = P.copy()
    for g in np.unique(sess):
        out[sess == g] = smooth_types(P[sess == g], switch)
    return out


def mixed_sequences(y, sess, mean_run: float, n_seq: int = 40, length: int = 100, seed: int = 0) -> list:
    """Synthetic mixed-type sequences: index arrays of runs of consecutive strokes, each run from a session of
    another type than the run before, run lengths geometric with mean ``mean_run`` (cut at the session's end)."""
    rng = np.random.default_rng(seed)
    ids = np.unique(sess)
    where = {g: np.flatnonzero(sess == g) for g in ids}
    label = {g: y[where[g][0]] for g in ids}
    out = []
    for _ in range(n_seq):
        parts, n, last = [], 0, -1
        while n < length:
            options = [g for g in ids if label[g] != last]
            g = options[rng.integers(len(options))]
            r = min(int(rng.geometric(1.0 / mean_run)), len(where[g]), length - n)
            a = int(rng.integers(0, len(where[g]) - r + 1))
            parts.append(where[g][a:a + r])
            n, last = n + r, label[g]
        out.append(np.concatenate(parts))
    return out


def sequence_scores(P, y, seqs, switch) -> tuple:
    """Accuracy over all strokes of ``seqs`` and over the first two strokes of each run (``switch`` None: raw)."""
    ok, n, ok_sw, n_sw = 0, 0, 0, 0
    for ix in seqs:
        pred = (P[ix] if switch is None else smooth_types(P[ix], switch)).argmax(axis=1)
        right = pred == y[ix]
        start = np.flatnonzero(np.diff(y[ix], prepend=-1) != 0)
        near = np.unique(np.concatenate([start, start + 1]).clip(0, len(ix) - 1))
        ok, n, ok_sw, n_sw = ok + int(right.sum()), n + len(ix), ok_sw + int(right[near].sum()), n_sw + len(near)
    return ok / n, ok_sw / n_sw


def choose_switch(P, y, sess) -> float:
    """The GRID value with the best mean accuracy over synthetic mixed sequences (DESIGN_RUNS) of ``P``."""
    seqs = [mixed_sequences(y, sess, r, seed=k) for k, r in enumerate(DESIGN_RUNS)]
    score = [np.mean([sequence_scores(P, y, s, sw)[0] for s in seqs]) for sw in GRID]
    return GRID[int(np.argmax(score))]


def nested(F, y, sess, blk, groups) -> tuple:
    """Outer folds over ``groups``: raw probabilities (n, 5), smoothed ones, the switch chosen per fold."""
    raw, smooth, chosen = np.zeros((len(y), len(TYPES))), np.zeros((len(y), len(TYPES))), []
    for g in np.unique(groups):
        test = groups == g
        train = ~test
        inner = np.zeros((int(train.sum()), len(TYPES)))
        tb = blk[train]
        for b in np.unique(tb):
            mask = np.zeros(len(y), bool)
            mask[np.flatnonzero(train)[tb == b]] = True
            inner[tb == b] = fit_predict(F, y, train & ~mask, mask)
        switch = choose_switch(inner, y[train], sess[train])
        chosen.append(switch)
        raw[test] = fit_predict(F, y, train, test)
        smooth[test] = smooth_by_session(raw[test], sess[test], switch)
        print(f"    fold {g}: switch {switch:g}", flush=True)
    return raw, smooth, chosen


def report(label: str, y, P) -> None:
    pred = P.argmax(axis=1)
    per = [np.mean(pred[y == k] == k) for k in range(len(TYPES))]
    print(f"  {label:<44} {100 * np.mean(pred == y):5.1f} % | "
          + " ".join(f"{c} {100 * p:3.0f}" for c, p in zip(TYPES, per)), flush=True)


def main() -> int:
    sessions = labelled_sessions()
    if sessions is None:
        return 0
    F, y, sess, blk = stroke_table(sessions)
    print(f"{len(y)} strokes of {len(np.unique(sess))} stroke sessions; switch grid {GRID} (0.8: none), chosen on "
          f"synthetic mixed sequences of mean runs {DESIGN_RUNS}; shipped TYPE_SWITCH {TYPE_SWITCH}")
    for proto, groups in (("LOSO", sess), ("LOBO", blk)):
        print(f"== {proto}")
        raw, smooth, chosen = nested(F, y, sess, blk, groups)
        report(f"{proto} raw (per stroke alone)", y, raw)
        report(f"{proto} smoothed, switch chosen nested", y, smooth)
        report(f"{proto} smoothed, shipped switch {TYPE_SWITCH}", y, smooth_by_session(raw, sess, TYPE_SWITCH))
        print(f"  chosen per fold: {dict(Counter(chosen))}")
        print(f"  synthetic mixed sequences from the {proto} raw probabilities, shipped switch {TYPE_SWITCH}: "
              f"mean run | accuracy raw → smoothed | first two strokes of each run raw → smoothed")
        for r in TEST_RUNS:
            seqs = mixed_sequences(y, sess, r, seed=100 + r)
            (a0, s0), (a1, s1) = sequence_scores(raw, y, seqs, None), sequence_scores(raw, y, seqs, TYPE_SWITCH)
            print(f"    {r:3d} | {100 * a0:5.1f} → {100 * a1:5.1f} % | {100 * s0:5.1f} → {100 * s1:5.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
