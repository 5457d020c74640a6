"""Study behind data/models/README.md: why phantoms and stroke types stay below target (issue 20).

Not a benchmark of the shipped model (that is ``benchmarks/real_play.py``) but the measurements of
the alternatives tried on the 34 sessions of ../shared/data/applewatch-sessions, so the figures
quoted in the README can be reproduced. Three parts:

1. **Gait cues** (phantoms). Per bout, over a ±``GAIT_WINDOW_S`` window around its peak: the
   gyro's principal component (sensor frame) and how much of its power lies at the window's
   dominant 0.55–1.3 Hz frequency ``f0`` (*purity*: a pendulum arm swing is a sinusoid), the crest
   factor of ``|ω|`` (peak / RMS: a stroke is a sharp burst), the even/odd harmonic ratio of the
   vertical specific force (step impacts at ``2 f0``), the planarity of the gyro (largest
   eigenvalue share), log peak angular rate and ``f0``. Printed: the per-session medians; the shipped gait check's
   scores (:mod:`segment.gait`); and the best any linear rule on the other cues can do *fitted on the walking session itself* (an upper bound: the
   share of its bouts rejected while rejecting no bout, or 1 % of the bouts, of the 26 stroke
   sessions).
2. **Stroke-type classifiers**, leave-one-session-out over the 26 stroke sessions: the shipped
   features and classifier; the same with the mirrored block (04-08 19:16–19:40) un-mirrored by
   hand (an oracle: specific force x and gyro y, z negated); ±0.6 s windows of the sensor-frame
   signals and of the gravity-frame signals (vertical / horizontal angular rate and specific
   force, gravity from a 3 s moving mean of the specific force) with a ridge classifier, a
   1-nearest-neighbour (Euclidean on the resampled windows) and ROCKET-style random-convolution
   features (max and proportion of positive values of 400 random dilated kernels) with a ridge
   classifier; and the shipped features standardised per session (each session to zero mean and
   unit variance). The oracle bounds any session-level mirror detector: a detector can at best
   un-mirror the sessions the oracle does.
3. **Why the left types fail**: the sessions' mean standardised feature vectors (the shipped type
   features), each session's nearest other sessions, and the cosine between the
   ``flip_left - topspin_left`` differences of the five recording blocks (one session of each type
   per block).

4. **The nuisance, undone** (the fresh look of the third session): per session, the share of
   strokes whose specific force along the watch's x axis is negative around the peak (the
   centripetal force of the swing points from the wrist to the elbow, so a negative x means the
   watch sits reversed along the forearm); the shipped classifier with that reversal undone per
   session (a 180° turn about the watch's z axis, estimated without labels), leave-one-session-out
   and leave-one-block-out (every session of the held-out one's recording block left out); ±0.6 s windows of
   channels unchanged by the reversal and by a mirror of the arm (force x and z, gyro y, the
   products force y·gyro z, force y·gyro x, gyro x·gyro z, and the magnitudes of force y, gyro x,
   gyro z) with shrinkage LDA; and the median time courses of ``|ω|`` and ``|f|`` (each scaled to
   its peak; unchanged by any placement of the watch and by a mirror) — RMS distance between the
   two left types of one block against that between sessions of one type in different blocks.

Usage: ``python benchmarks/real_play_study.py [--part 1|2|3|4]`` (a few minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from real_play import TYPES, labelled_sessions, recording_block  # noqa: E402  (also sets the thread variables)

import numpy as np  # noqa: E402
from scipy.ndimage import uniform_filter1d  # noqa: E402
from sklearn.linear_model import LogisticRegression, RidgeClassifier, RidgeClassifierCV  # noqa: E402
from sklearn.neighbors import KNeighborsClassifier  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402

from segment.bouts import BoutSignals, bout_features  # noqa: E402
from segment.gait import WALKING_SCORE, walking  # noqa: E402
from segment.rhythm import refine_bouts  # noqa: E402
from segment.stroke_model import NON_STROKE, type_accuracy  # noqa: E402
from segment.stroke_types import StrokeClassifier  # noqa: E402
from segment.train import TYPE_FEATURES  # noqa: E402

TYPE_C = 0.1
"""The type classifier's strength of the model these figures were measured against (before clipping,
issue 20 fourth session; the shipped model now uses segment.train.TYPE_C and TYPE_CLIP)."""

GAIT_WINDOW_S = 3.0
"""Half-width (s) of the gait-cue window."""
WALKING = "fast_rest_2021-03-02_00_20_40"
"""The rest session in which the player walks or jogs (54.6 phantom strokes per minute)."""
GRAVITY_MEAN_S = 3.0
"""Length (s) of the moving mean of the specific force taken as the gravity direction (sensor frame)."""


def mirrored(name: str) -> bool:
    """Whether a session is of the mirrored block (2021-04-08 19:16–19:40, by its name's start time)."""
    return "2021-04-08_19_" in name and int(name[-5:-3]) <= 40


def unmirror(signals: BoutSignals) -> BoutSignals:
    """The reflection that maps the mirrored block onto the others: force x, gyro y and z negated."""
    v = signals.vectors * np.array([1.0, -1.0, -1.0, -1.0, 1.0, 1.0])
    return BoutSignals(signals.t, signals.activity, signals.second, v, signals.kind)


def vertical_split(signals: BoutSignals):
    """Gravity direction (N, 3, sensor frame) and the vertical / horizontal parts of gyro and force.

    Returns ``up`` and ``(gv, gh, fv, fh)``: angular rate (rad/s) along / across gravity, specific
    force (m/s²) along / across it (``fv`` includes gravity's ``|g|``).
    """
    g, f = signals.vectors[:, :3], signals.vectors[:, 3:]
    step = float(np.median(np.diff(signals.t)))
    mean = uniform_filter1d(f, max(1, round(GRAVITY_MEAN_S / step)), axis=0)
    up = mean / np.linalg.norm(mean, axis=1, keepdims=True)
    gv, fv = np.einsum("ij,ij->i", g, up), np.einsum("ij,ij->i", f, up)
    return up, (gv, np.linalg.norm(g - gv[:, None] * up, axis=1), fv, np.linalg.norm(f - fv[:, None] * up, axis=1))


def _band(power: np.ndarray, freq: np.ndarray, centre: np.ndarray, width: float = 0.12) -> np.ndarray:
    """Power (k,) of spectra ``power`` (k, F) within ``width`` Hz of ``centre`` (k,)."""
    return (power * (np.abs(freq[None, :] - centre[:, None]) <= width)).sum(axis=1)


def gait_cues(signals: BoutSignals, hits: np.ndarray) -> np.ndarray:
    """Gait cues (k, 6) of the bouts peaking at times ``hits`` (s): purity, crest, log even/odd
    harmonic ratio, planarity, log peak |ω|, f0 (Hz) — see the module docstring."""
    t = signals.t
    step = float(np.median(np.diff(t)))
    half = round(GAIT_WINDOW_S / step)
    idx = np.clip(np.searchsorted(t, hits)[:, None] + np.arange(-half, half)[None, :], 0, len(t) - 1)
    gyro = signals.vectors[:, :3][idx]                                           # (k, W, 3)
    centred = gyro - gyro.mean(axis=1, keepdims=True)
    evals, evecs = np.linalg.eigh(np.einsum("kwi,kwj->kij", centred, centred))
    principal = np.einsum("kwi,ki->kw", centred, evecs[:, :, -1])
    taper = np.hanning(idx.shape[1])
    freq = np.fft.rfftfreq(idx.shape[1], step)
    power = np.abs(np.fft.rfft(principal * taper, axis=1)) ** 2
    f0 = freq[np.argmax(np.where((freq >= 0.55) & (freq <= 1.3), power, -1.0), axis=1)]
    purity = _band(power, freq, f0) / power[:, freq > 0.2].sum(axis=1)
    fv = vertical_split(signals)[1][2][idx]
    vert = np.abs(np.fft.rfft((fv - fv.mean(axis=1, keepdims=True)) * taper, axis=1)) ** 2
    even = _band(vert, freq, 2 * f0) + _band(vert, freq, 4 * f0)
    odd = _band(vert, freq, f0) + _band(vert, freq, 3 * f0)
    norm = np.linalg.norm(gyro, axis=2)
    crest = norm.max(axis=1) / np.sqrt((norm ** 2).mean(axis=1))
    return np.column_stack([purity, crest, np.log(even / (odd + 1e-9) + 1e-3), evals[:, -1] / evals.sum(axis=1),
                            np.log(norm[:, half] + 1e-6), f0])


def part_gait(sessions: list) -> None:
    names = ["purity", "crest", "log_even/odd", "planarity", "log_peak", "f0"]
    print(f"== 1. gait cues per session (medians over its bouts, ±{GAIT_WINDOW_S:.0f} s windows): " + ", ".join(names))
    cues = {}
    for name, rec, signals, bouts, _, _ in sessions:
        cues[name] = gait_cues(signals, bouts["hit_time"].to_numpy(float))
        print(f"  {name:<42} " + " ".join(f"{v:7.2f}" for v in np.median(cues[name], axis=0)))
    scores = {name: walking(signals.t, signals.vectors[:, :3], signals.vectors[:, 3:],
                            bouts["hit_time"].to_numpy(float))[1] for name, _, signals, bouts, _, _ in sessions}
    top = max((n for n in scores if "rest" not in n), key=lambda n: scores[n].max())
    print(f"  the shipped gait check (segment.gait.walking, complementary-filter gravity): {WALKING} median "
          f"{np.median(scores[WALKING]):.2f}, {np.mean(scores[WALKING] > WALKING_SCORE) * 100:.0f} % of its bouts "
          f"above {WALKING_SCORE}; highest stroke bout {scores[top].max():.2f} ({top}); other rest sessions' bouts "
          f"above: {sum(int((v > WALKING_SCORE).sum()) for n, v in scores.items() if 'rest' in n and n != WALKING)}")
    strokes = np.vstack([c for n, c in cues.items() if "rest" not in n])
    walk = cues[WALKING]
    X = np.vstack([strokes, walk])
    y = np.r_[np.zeros(len(strokes), bool), np.ones(len(walk), bool)]
    for cols, label in ((slice(0, 5), "all but f0"), (slice(0, 6), "all six")):
        Z = StandardScaler().fit_transform(X[:, cols])
        score = LogisticRegression(C=1.0, max_iter=5000).fit(Z, y).decision_function(Z)
        s0 = score[~y]
        print(f"  a linear rule on {label}, fitted on {WALKING} itself (upper bound): rejects "
              f"{100 * np.mean(score[y] > s0.max()):.0f} % of its {len(walk)} bouts while rejecting no stroke bout, "
              f"{100 * np.mean(score[y] > np.quantile(s0, 0.99)):.0f} % while rejecting 1 % of the {len(s0)} stroke "
              f"bouts (≤ 1 phantom/min over the rest sessions needs ≥ 92 %)")


def windows(signals: BoutSignals, hits: np.ndarray, half_s: float = 0.6, points: int = 31) -> np.ndarray:
    """Signals (k, 10, points) around each peak: gyro xyz, force xyz (sensor frame), then gv, gh, fv, fh."""
    channels = np.column_stack([signals.vectors, *vertical_split(signals)[1]])
    grid = hits[:, None] + np.linspace(-half_s, half_s, points)[None, :]
    return np.stack([np.interp(grid, signals.t, channels[:, c]) for c in range(channels.shape[1])], axis=1)


def random_kernels(channels: int, points: int, count: int = 400, seed: int = 0) -> list:
    """ROCKET-style kernels: (weights, dilation, channels, channel weights, bias), lengths 7/9/11."""
    rng = np.random.default_rng(seed)
    kernels = []
    for _ in range(count):
        length = int(rng.choice([7, 9, 11]))
        w = rng.normal(size=length)
        dilation = int(2 ** rng.uniform(0, np.log2((points - 1) / (length - 1))))
        chosen = rng.choice(channels, size=int(rng.integers(1, 4)), replace=False)
        kernels.append((w - w.mean(), dilation, chosen, rng.normal(size=len(chosen)), rng.uniform(-1, 1)))
    return kernels


def rocket_features(X: np.ndarray, kernels: list) -> np.ndarray:
    """Max and proportion of positive values (n, 2 K) of every kernel over windows X (n, C, P)."""
    n, _, P = X.shape
    out = np.empty((n, 2 * len(kernels)))
    for i, (w, dilation, chosen, cw, bias) in enumerate(kernels):
        x = np.einsum("ncp,c->np", X[:, chosen], cw)
        pad = (len(w) - 1) * dilation // 2
        taps = np.arange(P)[:, None] + dilation * np.arange(len(w))[None, :]
        y = np.pad(x, ((0, 0), (pad, pad)))[:, taps] @ w + bias
        out[:, 2 * i], out[:, 2 * i + 1] = y.max(axis=1), (y > 0).mean(axis=1)
    return out


def leave_one_out(blocks: list, labels: list, make, groups: list | None = None) -> tuple:
    """Leave-one-session-out predictions: ``blocks`` (per session, (k_i, d)), ``labels`` (k_i,).

    ``groups`` (per session), optional: leave out every session of the held-out session's group.
    """
    true, pred = [], []
    for i in range(len(blocks)):
        train = [j for j in range(len(blocks)) if j != i and (groups is None or groups[j] != groups[i])]
        model = make().fit(np.vstack([blocks[j] for j in train]), np.concatenate([labels[j] for j in train]))
        true.append(labels[i])
        pred.append(model.predict(blocks[i]))
    return np.concatenate(true), np.concatenate(pred)


def _report(label: str, true: np.ndarray, pred: np.ndarray) -> None:
    acc, m = type_accuracy(true, pred, TYPES)
    per = m.diagonal() / np.maximum(m.sum(axis=1), 1)
    print(f"  {label:<58} {100 * acc:5.1f} % | " + " ".join(f"{c} {100 * p:3.0f}" for c, p in zip(TYPES, per)))


def part_types(sessions: list) -> None:
    play = [s for s in sessions if s[5][0] != NON_STROKE]
    labels = [np.asarray(s[5], dtype=str) for s in play]
    hits = [refine_bouts(s[2].t, s[2].activity, s[3])["hit_time"].to_numpy(float) for s in play]
    print(f"== 2. stroke type, leave-one-session-out over {len(play)} stroke sessions (overall | per type)")
    shipped = lambda: StrokeClassifier(C=TYPE_C)
    ridge = lambda: make_pipeline(StandardScaler(), RidgeClassifier(alpha=10.0))
    ridge_cv = lambda: make_pipeline(StandardScaler(), RidgeClassifierCV(alphas=np.logspace(-1, 4, 8)))
    nearest = lambda: KNeighborsClassifier(1)
    for fix in (False, True):
        tag = ", mirrored block un-mirrored by hand (oracle)" if fix else ""
        signals = [unmirror(s[2]) if fix and mirrored(s[0]) else s[2] for s in play]
        refined = [refine_bouts(s[2].t, s[2].activity, s[3]) for s in play]
        feats = [bout_features(sig, r)[TYPE_FEATURES].to_numpy(float) for sig, r in zip(signals, refined)]
        _report("shipped features + classifier" + tag, *leave_one_out(feats, labels, shipped))
        if not fix:
            own = [(f - f.mean(axis=0)) / (f.std(axis=0) + 1e-9) for f in feats]
            _report("shipped features standardised per session + classifier", *leave_one_out(own, labels, shipped))
        win = [windows(sig, h) for sig, h in zip(signals, hits)]
        scale = np.concatenate(win).std(axis=(0, 2), keepdims=True)
        for name, cs in (("sensor frame", slice(0, 6)), ("gravity frame", slice(6, 10))):
            W = [w[:, cs] / scale[:, cs] for w in win]
            flat = [w.reshape(len(w), -1) for w in W]
            _report(f"{name} ±0.6 s windows, ridge" + tag, *leave_one_out(flat, labels, ridge))
            _report(f"{name} ±0.6 s windows, 1-nearest-neighbour" + tag, *leave_one_out(flat, labels, nearest))
            kernels = random_kernels(W[0].shape[1], W[0].shape[2])
            rocket = [rocket_features(w, kernels) for w in W]
            _report(f"{name} windows, random convolutions + ridge" + tag, *leave_one_out(rocket, labels, ridge_cv))


def short(name: str) -> str:
    return name.replace("fast_", "f_").replace("slow_", "s_").replace("2021-", "")


def part_why(sessions: list) -> None:
    play = [s for s in sessions if s[5][0] != NON_STROKE]
    X = [s[4][TYPE_FEATURES].to_numpy(float) for s in play]
    allx = np.vstack(X)
    mu, sd = allx.mean(axis=0), allx.std(axis=0) + 1e-9
    M = np.array([((x - mu) / sd).mean(axis=0) for x in X])
    D = np.linalg.norm(M[:, None] - M[None], axis=2)
    spread = np.mean([((((x - mu) / sd) - m) ** 2).sum(axis=1).mean() for x, m in zip(X, M)])
    print(f"== 3. session means of the {len(TYPE_FEATURES)} standardised type features: mean squared spread of a "
          f"stroke around its session's mean {spread:.1f}, median squared distance between session means "
          f"{np.median(D[np.triu_indices(len(play), 1)] ** 2):.1f}; nearest other sessions:")
    names = [s[0] for s in play]
    for i, name in enumerate(names):
        near = np.argsort(D[i])[1:4]
        print(f"  {short(name):<30} " + ", ".join(f"{short(names[j])} {D[i, j]:.1f}" for j in near))
    blocks = {}
    for i, name in enumerate(names):
        blocks.setdefault(recording_block(name), {})[play[i][5][0]] = i
    pairs = [(b["flip_left"], b["topspin_left"]) for b in blocks.values() if "flip_left" in b and "topspin_left" in b]
    V = np.array([M[a] - M[b] for a, b in pairs])
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    cos = V @ V.T
    off = cos[np.triu_indices(len(pairs), 1)]
    left = [i for p in pairs for i in p]
    partner = {a: b for p in pairs for a, b in (p, p[::-1])}
    same = sum(left[int(np.argsort(D[i, left])[1])] == partner[i] for i in left)
    print(f"  {len(pairs)} blocks hold both left types; for {same} of {len(left)} left sessions the nearest other "
          f"left session is the other type of the same block; cosine between the blocks' flip_left − topspin_left "
          f"differences: {off.min():+.2f} … {off.max():+.2f} (mean {off.mean():+.2f})")


def reversed_share(signals: BoutSignals, hits: np.ndarray) -> np.ndarray:
    """Per stroke (k,): whether the mean specific force along sensor x over ±0.1 s of the peak is negative."""
    grid = hits[:, None] + np.linspace(-0.1, 0.1, 11)[None, :]
    return np.interp(grid, signals.t, signals.vectors[:, 3]).mean(axis=1) < 0


def turned(signals: BoutSignals) -> BoutSignals:
    """The signals with the watch turned 180° about its z axis (x and y of gyro and force negated)."""
    v = signals.vectors * np.array([-1.0, -1.0, 1.0, -1.0, -1.0, 1.0])
    return BoutSignals(signals.t, signals.activity, signals.second, v, signals.kind)


def invariant_windows(signals: BoutSignals, hits: np.ndarray, points: int = 13) -> np.ndarray:
    """Features (k, 9 * (points + 4)) of the channels a forearm reversal and an arm mirror leave alone."""
    w = windows(signals, hits, points=61)
    gx, gy, gz, fx, fy, fz = (w[:, c] for c in range(6))
    chans = [fx, fz, gy, fy * gz / 10, fy * gx / 10, gx * gz / 10, np.abs(fy), np.abs(gx), np.abs(gz)]
    pick = np.linspace(0, 60, points).round().astype(int)
    return np.column_stack([np.column_stack([c[:, pick], c.min(1), c.max(1), c.std(1), c.mean(1)]) for c in chans])


def part_nuisance(sessions: list) -> None:
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    play = [s for s in sessions if s[5][0] != NON_STROKE]
    labels = [np.asarray(s[5], dtype=str) for s in play]
    refined = [refine_bouts(s[2].t, s[2].activity, s[3]) for s in play]
    hits = [r["hit_time"].to_numpy(float) for r in refined]
    share = [float(reversed_share(s[2], h).mean()) for s, h in zip(play, hits)]
    print("== 4. the watch reversed along the forearm (share of strokes with force x < 0 at the peak): "
          + ", ".join(f"{short(s[0])} {x:.2f}" for s, x in zip(play, share) if x > 0.05))
    fixed = [turned(s[2]) if x > 0.5 else s[2] for s, x in zip(play, share)]
    feats = [bout_features(sig, r)[TYPE_FEATURES].to_numpy(float) for sig, r in zip(fixed, refined)]
    shipped = lambda: StrokeClassifier(C=TYPE_C)
    _report("shipped features + classifier, reversal undone per session", *leave_one_out(feats, labels, shipped))
    block = [recording_block(s[0]) for s in play]
    plain = [bout_features(s[2], r)[TYPE_FEATURES].to_numpy(float) for s, r in zip(play, refined)]
    _report("the same, leave-one-block-out, shipped", *leave_one_out(plain, labels, shipped, block))
    _report("the same, leave-one-block-out, reversal undone", *leave_one_out(feats, labels, shipped, block))
    lda = lambda: make_pipeline(StandardScaler(), LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto"))
    _report("reversal- and mirror-invariant ±0.6 s windows, shrinkage LDA", *leave_one_out(
        [invariant_windows(sig, h) for sig, h in zip(fixed, hits)], labels, lda))
    grid = np.linspace(-0.6, 0.6, 61)
    courses = []
    for s, h in zip(play, hits):
        g = h[:, None] + grid[None, :]
        c = [np.median(np.interp(g, s[2].t, x), axis=0) for x in (s[2].activity, s[2].second + 9.81)]
        courses.append(np.concatenate([x / x.max() for x in c]))
    C = np.array(courses)
    D = np.sqrt(((C[:, None] - C[None]) ** 2).mean(axis=2))
    kind = [lab[0] for lab in labels]
    n = range(len(play))
    pair = [D[i, j] for i in n for j in n if i < j and block[i] == block[j]
            and {kind[i], kind[j]} == {"flip_left", "topspin_left"}]
    same = [D[i, j] for i in n for j in n if i < j and block[i] != block[j] and kind[i] == kind[j]]
    left = [i for i in n if kind[i].endswith("_left")]
    twin = sum(kind[int(np.argsort(D[i])[1])] != kind[i] and kind[int(np.argsort(D[i])[1])].endswith("_left")
               and block[int(np.argsort(D[i])[1])] == block[i] for i in left)
    print(f"  median courses of |ω| and |f| (scaled to their peaks): flip_left vs topspin_left of one block "
          f"{min(pair):.3f}–{max(pair):.3f} apart (RMS), one type in two blocks median {np.median(same):.3f}; for "
          f"{twin} of {len(left)} left sessions the nearest session is the other left type of the same block")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", type=int, choices=(1, 2, 3, 4), help="one part only")
    args = parser.parse_args(argv)
    sessions = labelled_sessions()
    if sessions is None:
        return 0
    for number, part in ((1, part_gait), (3, part_why), (4, part_nuisance), (2, part_types)):
        if args.part in (None, number):
            part(sessions)
    return 0


if __name__ == "__main__":
    sys.exit(main())
