"""Benchmark: real play — strokes and only strokes, and which stroke it was (issue 20).

Leave-one-session-out on ../shared/data/applewatch-sessions (34 labelled Apple Watch sessions, wrist
IMU at 50 Hz; 26 stroke sessions of five types, 8 rest sessions): for every session, a stroke model
is trained (:func:`segment.train.fit_stroke_model`) on the bouts of the 33 others and applied to it
(:func:`segment.stroke_model.judge_bouts`). Printed, per session and in total:

- rest sessions: phantom strokes per minute (kept bouts / minutes; target ≤ 1);
- stroke sessions: rhythm agreement — the median interval between detected strokes within 5 % of
  the recording's own rhythm, the fundamental of the gyro magnitude's autocorrelation (its shortest
  strong peak, :func:`segment.rhythm.session_rhythm`; target ≥ 98 % of sessions). Printed beside it:
  the highest autocorrelation peak (:func:`segment.rhythm.signal_period`, the reference of the last
  session's figures) and the ball robot's nominal period (``play.ball_robot_period_s``). The highest
  peak is the wrong reference where alternate strokes differ: in fast_block_2021-04-08_20_23_58 it
  is 2.295 s, twice the 1.138 s fundamental, while the ball robot fires every 1.166 s and the
  detected strokes are 1.177 s apart;
- bouts rejected as walking (:mod:`segment.gait`) in rest and in stroke sessions (must be 0);
- stroke type: accuracy over all detected strokes of stroke sessions and per type, confusion matrix
  (targets ≥ 95 %, ≥ 90 % per type), smoothed along the session's strokes (the model's
  ``type_switch``, :mod:`segment.type_context`), and beside it the classifier's call of each stroke
  alone (``stroke_type_raw``);
- the same phantom / rhythm figures for two baselines: a peak threshold with fixed windows
  (:class:`segment.baselines.PeakWindowDetector`) and the stopping detector without the stroke
  decision and without the rhythm repair;
- stroke type leave-one-*block*-out (:func:`leave_one_block_out`): the held-out session's four
  block mates (the other types of the same day and wearing) leave training too;
- a later-day check: the model trained on all 34 sessions on applewatch-fast-backhand-topspin
  (2021-04-12, a backhand topspin = ``topspin_left``);
- unchanged elsewhere: simulated sessions and BROAD through the new hook with no model (F1,
  per-sample agreement, against the detector alone).

One configuration for every session; nothing is tuned per file.

Usage: ``python benchmarks/real_play.py [--quick]`` (``--quick``: 12 sessions)
"""
from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from mocap.io import Recording  # noqa: E402
from segment.baselines import PeakWindowDetector  # noqa: E402
from segment.bouts import bout_features  # noqa: E402
from segment.rhythm import refine_bouts, session_rhythm, signal_period  # noqa: E402
from segment.stroke_model import NON_STROKE, judge_bouts, type_accuracy  # noqa: E402
from segment.train import bout_labels, fit_stroke_model, recording_bouts  # noqa: E402

DATA = REPO.parent / "shared" / "data"
TYPES = ["block", "flip_left", "flip_right", "topspin_left", "topspin_right"]


def labelled_sessions(limit: int | None = None) -> list | None:
    """:func:`load_sessions` with warnings silenced, or None (after saying so) when
    ../shared/data/applewatch-sessions is not present."""
    if not (DATA / "applewatch-sessions").is_dir():
        print("../shared/data/applewatch-sessions not present: skipped")
        return None
    warnings.simplefilter("ignore")
    return load_sessions(limit)


def load_sessions(limit: int | None = None) -> list:
    """[(name, rec, signals, detector bouts, features, labels)] of the labelled sessions."""
    folders = sorted((DATA / "applewatch-sessions").iterdir())
    if limit:
        folders = folders[::max(1, len(folders) // limit)][:limit]
    out = []
    for folder in folders:
        rec = Recording.load(folder)
        signals, bouts, _ = recording_bouts(rec, "imu")
        refined = refine_bouts(signals.t, signals.activity, bouts)
        out.append((folder.name, rec, signals, bouts, bout_features(signals, refined), bout_labels(rec, refined)))
    return out


def recording_block(name: str) -> str:
    """The recording block of a session (by its name's date and start time): 04-08 19:16–19:40
    (mirrored), 19:51–20:14, 20:19–20:35, 20:44–20:50 (two extra topspin_right), 04-09 fast, 04-09 slow;
    each of the first three and the 04-09 blocks holds one session per type."""
    day, minute = name[-19:-9], int(name[-8:-6]) * 60 + int(name[-5:-3])
    if day == "2021-04-09":
        return f"{day} {name.split('_')[0]}"
    return f"{day} " + ("19:16" if minute <= 19 * 60 + 40 else "19:51" if minute <= 20 * 60 + 14
                        else "20:19" if minute <= 20 * 60 + 35 else "20:44")


def leave_one_block_out(sessions: list) -> None:
    """Stroke type with every session of the held-out session's recording block left out of training.

    Leave-one-session-out keeps the held-out session's block mates (the other four types, same
    day and wearing) in training; this protocol does not, as for sessions of a later day.
    """
    true, pred, raw, lines = [], [], [], []
    blocks = [recording_block(s[0]) if s[5][0] != NON_STROKE else None for s in sessions]
    for block in sorted({b for b in blocks if b is not None}):
        train = [s for s, b in zip(sessions, blocks) if b != block]
        model = fit_stroke_model(pd.concat([s[4] for s in train], ignore_index=True),
                                 np.concatenate([s[5] for s in train]), "imu", "wrist")
        for s in (s for s, b in zip(sessions, blocks) if b == block):
            kept, _ = judge_bouts(s[2], s[3], model)
            true += [s[5][0]] * len(kept)
            pred += list(kept["stroke_type"])
            raw += list(kept.get("stroke_type_raw", kept["stroke_type"]))
            calls = kept["stroke_type"].value_counts()
            lines.append(f"    {s[0]:<42} {s[5][0]:<13} " + ", ".join(f"{c} {n}" for c, n in calls.items()))
    acc, m = type_accuracy(np.array(true, dtype=object), np.array(pred, dtype=object), TYPES)
    per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
    print(f"== leave-one-block-out (all sessions of the held-out recording block left out): stroke type right for "
          f"{100 * acc:.1f} % of {len(true)} strokes; per type: "
          + ", ".join(f"{c} {100 * p:.0f} %" for c, p in zip(TYPES, per)))
    print("  confusion matrix (rows true, columns predicted): " + " ".join(" ".join(f"{v:d}" for v in line).join("[]")
                                                                         for line in m))
    raw_figure(np.array(true, dtype=object), np.array(raw, dtype=object))
    print("  per held-out session, the types its strokes were given (most frequent first):\n" + "\n".join(lines))


def interval_error(hits: np.ndarray, period: float) -> float:
    """Median interval between hit times (s) relative to ``period`` minus 1 (NaN for < 2 hits)."""
    iv = np.diff(np.sort(hits))
    return float(np.median(iv) / period - 1.0) if len(iv) else float("nan")


def evaluate(sessions: list) -> dict:
    rows, true, pred, raw = [], [], [], []
    for i, (name, rec, signals, bouts, _, _) in enumerate(sessions):
        others = [s for j, s in enumerate(sessions) if j != i]
        model = fit_stroke_model(pd.concat([s[4] for s in others], ignore_index=True),
                                 np.concatenate([s[5] for s in others]), "imu", "wrist")
        kept, rejected = judge_bouts(signals, bouts, model)
        label = rec.session["play"]["stroke_type"]
        minutes = float(signals.t[-1] - signals.t[0]) / 60.0
        peak_period = signal_period(signals.t, signals.activity)
        own, _ = session_rhythm(signals.t, signals.activity)
        robot = float(rec.session["play"].get("ball_robot_period_s", float("nan")))
        peaks = PeakWindowDetector().segments(signals.t, signals.activity)
        row = dict(name=name, label=label, minutes=minutes, bouts=len(bouts), kept=len(kept), rejected=len(rejected),
                   own=own, robot=robot, peak_period=peak_period, err=interval_error(kept["hit_time"].to_numpy(), own),
                   err_peak_ref=interval_error(kept["hit_time"].to_numpy(), peak_period),
                   err_det=interval_error(bouts["hit_time"].to_numpy(), own),
                   err_peak=interval_error(peaks["hit_time"].to_numpy(), own), peaks=len(peaks),
                   repaired=kept.attrs.get("repaired", {}),
                   walking=int(rejected["reason"].astype(str).str.startswith("walking").sum()))
        if label != NON_STROKE and "stroke_type" in kept.columns:
            row["type_acc"] = float((kept["stroke_type"] == label).mean()) if len(kept) else float("nan")
            row["predicted"] = kept["stroke_type"].value_counts().to_dict()
            true += [label] * len(kept)
            pred += list(kept["stroke_type"])
            raw += list(kept.get("stroke_type_raw", kept["stroke_type"]))
        rows.append(row)
        print(f"  {name:<42} {label:<13} {len(bouts):>3} bouts → {len(kept):>3} kept, {len(rejected):>3} rejected"
              f"{' ' + str(row['repaired']) if row['repaired'] else ''}; "
              + (f"{len(kept) / minutes:5.1f} phantom/min (detector alone {len(bouts) / minutes:5.1f}, "
                 f"peak threshold {len(peaks) / minutes:5.1f})" if label == NON_STROKE else
                 f"median interval {100 * row['err']:+6.1f} % of own rhythm {own:.3f} s (ball robot {robot:.3f} s, "
                 f"autocorrelation peak {peak_period:.3f} s; detector alone "
                 f"{100 * row['err_det']:+6.1f} %, peak threshold {100 * row['err_peak']:+6.1f} %); type right "
                 f"{100 * row.get('type_acc', float('nan')):5.1f} %"))
    return dict(rows=rows, true=np.array(true, dtype=object), pred=np.array(pred, dtype=object),
                raw=np.array(raw, dtype=object))


def raw_figure(true: np.ndarray, raw: np.ndarray) -> None:
    """The stroke-type accuracy of the classifier's call of each stroke alone (no smoothing along the strokes)."""
    acc, m = type_accuracy(true, raw, TYPES)
    per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
    print(f"  without the smoothing along the strokes (stroke_type_raw): {100 * acc:.1f} %; per type: "
          + ", ".join(f"{c} {100 * p:.0f} %" for c, p in zip(TYPES, per)))


def summary(result: dict) -> None:
    rows = result["rows"]
    rest = [r for r in rows if r["label"] == NON_STROKE]
    play = [r for r in rows if r["label"] != NON_STROKE]
    minutes = sum(r["minutes"] for r in rest)
    print("== summary (leave-one-session-out)")
    if rest:
        worst = max(rest, key=lambda r: r["kept"] / r["minutes"])
        print(f"  rest sessions ({len(rest)}, {minutes:.1f} min): phantom strokes/min — with the stroke decision "
              f"{sum(r['kept'] for r in rest) / minutes:.2f} (target ≤ 1; worst session {worst['name']} "
              f"{worst['kept'] / worst['minutes']:.1f}/min), detector alone {sum(r['bouts'] for r in rest) / minutes:.2f}, "
              f"peak threshold + fixed windows {sum(r['peaks'] for r in rest) / minutes:.2f}; median over the sessions "
              f"{np.median([r['kept'] / r['minutes'] for r in rest]):.2f} (detector alone "
              f"{np.median([r['bouts'] / r['minutes'] for r in rest]):.2f}); without the worst session "
              f"{sum(r['kept'] for r in rest if r is not worst) / (minutes - worst['minutes']):.2f}")
    print(f"  rejected as walking (the gait check): {sum(r['walking'] for r in rest)} bouts of the rest sessions, "
          f"{sum(r['walking'] for r in play)} of the stroke sessions (must be 0)")
    if play:
        ok = lambda key: np.mean([abs(r[key]) <= 0.05 for r in play])
        print(f"  stroke sessions ({len(play)}): median interval within 5 % of the own rhythm (the fundamental: "
              f"shortest strong autocorrelation peak) — ours {100 * ok('err'):.1f} % (target ≥ 98 %), detector alone "
              f"{100 * ok('err_det'):.1f} %, peak threshold {100 * ok('err_peak'):.1f} %; ours against the highest "
              f"autocorrelation peak (last session's reference) {100 * ok('err_peak_ref'):.1f} %")
        ref = [f"{r['name']} {r['peak_period']:.3f} s" for r in play if abs(r["peak_period"] / r["own"] - 1) > 0.05]
        print(f"  the own rhythm agrees with the ball robot's period within 15 % in "
              f"{sum(abs(r['own'] / r['robot'] - 1) <= 0.15 for r in play)} of {len(play)} sessions; the highest "
              f"autocorrelation peak is a multiple of it in: {'; '.join(ref) or 'none'}")
        off = [f"{r['name']} {100 * r['err']:+.1f} %" for r in play if not abs(r["err"]) <= 0.05]
        if off:
            print(f"  outside 5 %: {'; '.join(off)}")
    if len(result["true"]):
        acc, m = type_accuracy(result["true"], result["pred"], TYPES)
        per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
        print(f"  stroke type right for {100 * acc:.1f} % of {len(result['true'])} detected strokes (target ≥ 95 %); per "
              f"type: " + ", ".join(f"{c} {100 * p:.0f} %" for c, p in zip(TYPES, per)) + " (target ≥ 90 % each)")
        print("  confusion matrix (rows true, columns predicted): " + " ".join(f"{c[:10]:>10}" for c in TYPES))
        for c, line in zip(TYPES, m):
            print(f"  {c:>50} " + " ".join(f"{v:>10d}" for v in line))
        raw_figure(result["true"], result["raw"])
        session_figures(play, result)


def session_figures(play: list, result: dict) -> None:
    """Per held-out session: what its strokes were called; the session vote; backhand types merged.

    The session vote (every stroke takes its session's most frequent predicted type) relies on a
    session holding one stroke type, as these do and real play does not: it is printed beside the
    per-stroke figure, never instead of it.
    """
    print("  per held-out session, the types its strokes were given (most frequent first):")
    for r in play:
        if "predicted" in r:
            calls = sorted(r["predicted"].items(), key=lambda kv: -kv[1])
            print(f"    {r['name']:<42} {r['label']:<13} " + ", ".join(f"{c} {n}" for c, n in calls))
    voted = [r for r in play if r.get("predicted")]
    right = [r for r in voted if max(r["predicted"], key=r["predicted"].get) == r["label"]]
    strokes = sum(r["kept"] for r in voted)
    print(f"  session vote (ONE TYPE PER SESSION assumed — true of these sessions, not of real play): {len(right)} of "
          f"{len(voted)} sessions right, {100 * sum(r['kept'] for r in right) / max(strokes, 1):.1f} % of the strokes")
    merge = lambda a: np.array(["backhand" if str(c).endswith("_left") else str(c) for c in a])
    true, pred = merge(result["true"]), merge(result["pred"])
    print(f"  with flip_left and topspin_left merged into one backhand class (4 classes): "
          f"{100 * float(np.mean(true == pred)):.1f} % right per stroke")


def later_day(sessions: list) -> None:
    folder = DATA / "applewatch-fast-backhand-topspin"
    if not folder.is_dir():
        return
    model = fit_stroke_model(pd.concat([s[4] for s in sessions], ignore_index=True),
                             np.concatenate([s[5] for s in sessions]), "imu", "wrist")
    rec = Recording.load(folder)
    signals, bouts, _ = recording_bouts(rec, "imu")
    kept, rejected = judge_bouts(signals, bouts, model)
    own = signal_period(signals.t, signals.activity)
    counts = kept["stroke_type"].value_counts().to_dict() if len(kept) else {}
    print(f"== later day ({folder.name}, 2021-04-12, model on all {len(sessions)} sessions): {len(bouts)} bouts → "
          f"{len(kept)} kept, {len(rejected)} rejected; median interval {100 * interval_error(kept['hit_time'].to_numpy(), own):+.1f} % "
          f"of its rhythm; types {counts} (true: topspin_left, a backhand topspin) → "
          f"{100 * counts.get('topspin_left', 0) / max(len(kept), 1):.1f} % right")


def unchanged() -> None:
    """Simulated and BROAD through the hook with no model: the same segments as the detector alone."""
    from mocap.sim import simulate_session
    from segment.bouts import BoutSignals
    from segment.segmentation import inside_segments, score_segments, segment_trajectory

    print("== unchanged where there is no stroke model (hook with rhythm repair, no decision)")
    for name, kwargs in (("default", {}), ("forehand", dict(style="forehand")), ("vigorous", dict(level="vigorous"))):
        rec = simulate_session(n_strokes=50, seed=0, **kwargs)
        from mocap.base import Trajectory
        traj = Trajectory.from_frame(rec.truth)
        seg = segment_trajectory(traj).segments
        kept, _ = judge_bouts(BoutSignals.from_trajectory(traj), seg)
        a, b = score_segments(seg, rec.strokes)["f1"], score_segments(kept, rec.strokes)["f1"]
        print(f"  simulated {name:<9} F1 detector {a:.3f}, through the hook {b:.3f} "
              f"{'same' if np.allclose(seg[['t_start', 't_end']], kept[['t_start', 't_end']]) else 'CHANGED'}")
    for folder in sorted(DATA.glob("broad-*")):
        rec = Recording.load(folder)
        phases = inside_segments(rec.imu["t"].to_numpy(dtype=float), rec.strokes)
        agree = lambda seg: 100 * float((inside_segments(rec.imu["t"].to_numpy(dtype=float), seg) == phases).mean())
        for source in ("poses", "imu"):
            signals, bouts, _ = recording_bouts(rec, source)
            print(f"  {folder.name:<26} {source:<5} agreement detector {agree(bouts):.2f} %, through the hook "
                  f"{agree(judge_bouts(signals, bouts)[0]):.2f} %")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="12 sessions only, no later-day / unchanged checks")
    args = parser.parse_args(argv)
    sessions = labelled_sessions(12 if args.quick else None)
    if sessions is None:
        return 0
    print(f"== leave-one-session-out over {len(sessions)} sessions")
    summary(evaluate(sessions))
    if not args.quick:
        leave_one_block_out(sessions)
        later_day(sessions)
        unchanged()
    return 0


if __name__ == "__main__":
    sys.exit(main())
