"""The end-to-end pipeline: recording → fuse → segment → learn → replay → report.

Each stage calls one stage API and writes the outputs its issue defines into the output folder.
The whole output folder is built under a temporary name and renamed at the end, so a failed run
(bad input, an internal error) leaves no half-written OUT behind.
"""
from __future__ import annotations

import contextlib
import gc
import json
import logging
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from mocap.base import atomic_dir, write_text
from mocap.base import InputError
from mocap.io import Recording

from .outputs import check_output_folder

log = logging.getLogger("strokelab")

STAGES = ("fuse", "segment", "learn", "replay", "report")
"""Stage names, in the order they run."""

REPORT_STREAMS = ("truth", "strokes", "ball", "ball2d")
"""Streams only the report stage reads (truth.csv, truth_strokes.csv, the ball): read when it starts,
not held through the other stages (truth.csv of an hour is ~160 MB in memory)."""


MAX_STROKE_DURATION = 5.0
"""Longest plausible stroke (s): table-tennis strokes last 1–2 s (paper Fig. 8); longer "strokes" are
motion bouts of other recordings (e.g. the BROAD trials), whose frame is not the table's."""

MAX_REPLAY_DURATION = MAX_STROKE_DURATION
"""Longest pattern (s) the replay stage plays on the arm."""


class Skip(Exception):
    """A stage has no input to work on; the message says why."""


@dataclass
class StageOutcome:
    """What one stage did: ``status`` is ``done`` or ``skipped`` (a failing stage aborts the run)."""

    stage: str
    status: str
    message: str = ""
    seconds: float = 0.0


@dataclass
class Context:
    """What the stages share while a pipeline runs (all in memory, written to ``work``)."""

    recording_path: Path  # as named in process.json and the report
    work: Path
    recording: Recording | None = None
    trajectory: object = None
    fusion_info: dict | None = None
    observations: object = None  # the optical observations fuse used (the report's optical-only curve)
    checked_observations: object = None  # those after fuse's camera check (FusionResult.checked_observations)
    optical: object = None  # the report's optical-only curve, made from them at the end of fuse (then dropped)
    segments: object = None
    detector: object = None  # the stopping detector fitted on the trajectory (not on IMU features)
    strokes: object = None
    patterns: object = None
    replay: object = None
    metrics: dict = field(default_factory=dict)
    progress: Callable | None = None
    stroke_model: str | None = None  # --stroke-model: a model file, 'none', or None (the shipped wrist model)
    stages: tuple = STAGES  # the stages this run runs


def _earlier(ctx: Context, attr: str, name: str, loader):
    """An earlier stage's output: in memory, else read from the work folder (a ``--stages`` rerun)."""
    value = getattr(ctx, attr)
    if value is None and (ctx.work / name).is_file():
        value = loader(ctx.work / name)
        setattr(ctx, attr, value)
    return value


def _stage_fuse(ctx: Context) -> str:
    from mocap.fusion import fuse

    rec = ctx.recording
    detected = ""
    if rec.optical_kind is None and rec.frames:
        _detect_blobs(ctx)
        rec, detected = ctx.recording, "blobs detected in frames/ → markers.csv; "
    has_imu, optical = rec.imu is not None, rec.optical_kind
    if optical is None:
        raise Skip("no optical stream: an inertial-only position drifts, so strokes are cut from "
                   "IMU features and no paddle trajectory is written")
    mode = "fused" if has_imu else "optical"
    from mocap.optical import optical_observations
    cpu, wall = time.process_time(), time.perf_counter()
    ctx.observations = optical_observations(rec)     # what fuse would compute; kept for the report
    tracking = (time.process_time() - cpu, time.perf_counter() - wall)
    result = fuse(rec, mode=mode, progress=ctx.progress, observations=ctx.observations)
    _count_tracking(result.info, *tracking)
    if result.observations is not None:         # fuse labelled the markers again (a mount turned back):
        ctx.observations = result.observations  # the report checks the cameras on them itself
    else:
        ctx.checked_observations = result.checked_observations
        _keep_optical_curve(ctx)
    result.save(ctx.work, overwrite=True)    # --force: earlier outputs were copied into work
    ctx.trajectory, ctx.fusion_info = result.trajectory, result.info
    for w in result.info.get("warnings", []):
        log.warning("fuse: %s: %s", w["code"], w["message"])
    compiled = result.info.get("compile")
    first = (f" (first run: {compiled['seconds']:.0f} s of it compiling the filter kernels, cached for later runs)"
             if compiled and compiled["seconds"] >= 1.0 else "")     # less: loaded from numba's cache
    return f"{detected}mode {mode}, {len(result.trajectory)} samples → trajectory.csv, fusion.json{first}"


def _keep_optical_curve(ctx: Context) -> None:
    """Replace the observations the fuse stage holds for the report (pose covariances, pixels: ~115 MB
    for an hour) by the one thing the report makes of them, the optical-only curve
    (:func:`mocap.optical.optical_trajectory` of the checked observations, ~20 MB), through the
    stages in between; nothing is kept when the report stage does not run. Should the curve fail,
    the observations stay and the report tries (and says why it has no curve) as before."""
    if "report" in ctx.stages:
        from mocap.optical import optical_trajectory
        try:
            ctx.optical = optical_trajectory(ctx.checked_observations)
        except Exception as exc:  # noqa: BLE001 - a comparison curve is optional; the report logs it
            log.debug("optical-only curve left to the report (%s)", exc)
            return
    ctx.observations = ctx.checked_observations = None


def _count_tracking(info: dict, cpu_s: float, wall_s: float) -> None:
    """fusion.json's ``timing`` with the optical tracking the stage did before ``fuse`` added, as
    ``fuse`` counts it when it tracks the session itself."""
    timing = info.get("timing")
    if not timing:
        return
    timing["cpu_s"] += cpu_s
    timing["wall_s"] += wall_s
    if timing["cpu_s"] > 0:
        timing["realtime_factor_cpu"] = info["duration_s"] / timing["cpu_s"]


def _detect_blobs(ctx: Context) -> None:
    """Raw IR frames but no optical stream: detect the blobs first (→ OUT/markers.csv).

    The blobs join an in-memory copy of the recording; the recording folder is not touched.
    """
    from dataclasses import replace

    from mocap.base import write_csv
    from mocap.optical import detect_recording

    markers = detect_recording(ctx.recording, progress=ctx.progress)
    write_csv(ctx.work / "markers.csv", markers)
    ctx.recording = replace(ctx.recording, streams={**ctx.recording.streams, "markers": markers})
    log.info("fuse: detected %d blobs in the raw frames → markers.csv", int(markers["u"].notna().sum()))


def _stage_segment(ctx: Context) -> str:
    from segment.bouts import BoutSignals
    from segment.resample import resample_strokes
    from segment.segmentation import segment_trajectory
    from segment.stroke_model import choose_model, judge_bouts, recording_placement
    from segment.train import segment_with_model
    from mocap.base import write_csv
    from mocap.base import Trajectory

    rejected = None
    if _earlier(ctx, "trajectory", "trajectory.csv", Trajectory.read_csv) is not None:
        model = choose_model(ctx.stroke_model, "pose", "paddle")
        found = segment_trajectory(ctx.trajectory, n=None)
        ctx.detector = found.detector
        ctx.segments, rejected = judge_bouts(BoutSignals.from_trajectory(ctx.trajectory), found.segments, model)
        what = "stroke" if len(ctx.segments) == 1 else "strokes"
    else:
        rec = ctx.recording
        if rec.imu is None:
            raise Skip("no trajectory and no IMU stream")
        model = choose_model(ctx.stroke_model, "imu", recording_placement(rec.session))
        ctx.segments, rejected, _ = segment_with_model(rec, "imu", model, n=None)
        what = ("stroke" if len(ctx.segments) == 1 else "strokes") + " from IMU features"
    write_csv(ctx.work / "segments.csv", ctx.segments)
    note = ""
    if model is not None:
        write_csv(ctx.work / "rejected.csv", rejected)
        types = (ctx.segments["stroke_type"].value_counts().to_dict()
                 if "stroke_type" in ctx.segments.columns else {})
        note = f"; stroke model: {len(rejected)} bouts rejected → rejected.csv" + (f", types {types}" if types else "")
    if ctx.trajectory is None:
        return f"{len(ctx.segments)} {what} → segments.csv (no strokes.npz: no paddle poses){note}"
    if len(ctx.segments) == 0:
        return f"no strokes found{note}"
    ctx.strokes = resample_strokes(ctx.trajectory, ctx.segments)
    ctx.strokes.save(ctx.work / "strokes.npz")
    return f"{len(ctx.segments)} {what} → segments.csv, strokes.npz{note}"


def _stage_learn(ctx: Context) -> str:
    from patterns.patternset import learn
    from segment.strokes import StrokeSet

    if _earlier(ctx, "strokes", "strokes.npz", StrokeSet.load) is None:
        if not (ctx.work / "segments.csv").is_file():
            raise Skip("no strokes.npz: the segment stage has not run (--stages segment,learn)")
        raise Skip("no strokes.npz (no paddle trajectory to learn from: strokes were cut from IMU features)")
    if len(ctx.strokes) < 3:
        n = len(ctx.strokes)
        raise Skip(f"only {n} stroke{'' if n == 1 else 's'}: at least 3 are needed to learn patterns")
    ctx.patterns = learn(ctx.strokes, progress=ctx.progress)
    ctx.patterns.save(ctx.work / "patterns.json")
    warning = long_strokes_warning(ctx.strokes)
    if warning:
        log.warning("learn: %s", warning)
    return f"{len(ctx.patterns.patterns)} patterns → patterns.json" + (f"; warning: {warning}" if warning else "")


def long_strokes_warning(strokes, limit: float = MAX_STROKE_DURATION) -> str | None:
    """A warning when strokes last longer than a table-tennis stroke can (None when all are plausible).

    Parameters
    ----------
    strokes : segment.strokes.StrokeSet
        ``times`` (k, n), s.
    limit : float
        Longest plausible stroke, s.
    """
    import numpy as np

    durations = strokes.times[:, -1] - strokes.times[:, 0]
    long = durations > limit
    if not long.any():
        return None
    return (f"{int(long.sum())} of {len(durations)} strokes last longer than {limit:g} s (up to "
            f"{float(durations.max()):.1f} s, median {float(np.median(durations)):.1f} s): table-tennis strokes "
            "last 1-2 s, so these are probably motion bouts, not strokes; check segments.csv before using "
            "the patterns")


def _stage_replay(ctx: Context) -> str:
    from patterns.patternset import PatternSet
    from playback.robot import embodied_stroke, replay_embodied

    if _earlier(ctx, "patterns", "patterns.json", PatternSet.load) is None:
        raise Skip("no patterns.json (the learn stage has not run or learned nothing)")
    duration = ctx.patterns.representative().duration
    if duration > MAX_REPLAY_DURATION:
        raise Skip(f"the representative pattern lasts {duration:.1f} s: not a table-tennis stroke "
                   f"(the arm replays strokes of at most {MAX_REPLAY_DURATION:.0f} s)")
    mapped = embodied_stroke(ctx.patterns, rate_hz=200.0)
    ctx.replay = replay_embodied(mapped, progress=ctx.progress)
    ctx.replay.save(ctx.work)
    verdict = "feasible" if ctx.replay.feasible else "NOT feasible: " + "; ".join(ctx.replay.reasons)
    return (f"representative pattern mapped onto the arm and replayed at 200 Hz (retimed "
            f"{mapped.report['time_scale']:.2f}x, {verdict}) → replay.csv, replay.json")


def _stage_report(ctx: Context) -> str:
    from dataclasses import replace

    from .report import build_report

    # the report names the recording as the user knows it (not a staging folder it was built in)
    if ctx.recording is not None:
        from mocap.base import release_freed_memory

        ctx.recording = ctx.recording.with_streams(REPORT_STREAMS)
        release_freed_memory()          # the CSV reader's chunks and checks (~100 MB for an hour of truth)
    rec = replace(ctx.recording, path=ctx.recording_path) if ctx.recording is not None else None
    path = build_report(ctx.work, recording=rec, detector=ctx.detector, observations=ctx.observations,
                        trajectory=ctx.trajectory, checked_observations=ctx.checked_observations,
                        patterns=ctx.patterns, strokes=ctx.strokes, optical=ctx.optical)
    return f"→ {path.name}"


_RUNNERS = {"fuse": _stage_fuse, "segment": _stage_segment, "learn": _stage_learn,
            "replay": _stage_replay, "report": _stage_report}


def parse_stages(text: str | None) -> tuple:
    """``"fuse,segment"`` → ``("fuse", "segment")`` in pipeline order; raises InputError."""
    if not text:
        return STAGES
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in STAGES]
    if unknown:
        raise InputError(f"unknown stage '{unknown[0]}' (stages: {', '.join(STAGES)})", field="--stages")
    return tuple(s for s in STAGES if s in names)


def process(recording: str | Path, out: str | Path, stages=STAGES, force: bool = False,
            progress_factory: Callable | None = None, recorded_as: str | Path | None = None,
            stroke_model: str | Path | None = None) -> list:
    """Run the pipeline on one recording.

    Parameters
    ----------
    recording : str or Path
        A v1 recording folder (read, validated, never modified).
    out : str or Path
        Output folder. An existing one is refused unless ``force``; with ``force`` its
        earlier outputs are kept as inputs for the stages that are not re-run.
    stages : sequence of str
        Subset of :data:`STAGES` to run.
    progress_factory : callable, optional
        ``progress_factory(stage_name)`` returns a ``progress(done, total)`` callback for that
        stage, or None; a callback with a ``close()`` method is closed when the stage ends.
    recorded_as : str or Path, optional
        Where the recording will be found once the caller has put it in place (process.json and
        the report name it); default ``recording``. The demo builds its recording in a staging
        folder that is renamed at the end.
    stroke_model : str or Path, optional
        The segment stage's stroke model, as ``strokelab segment --stroke-model``: a model file,
        ``"none"``, or None (the shipped wrist model for wrist-IMU recordings, no model otherwise).

    Returns
    -------
    list of StageOutcome
    """
    recording, out = Path(recording), Path(out)
    if out.resolve() == recording.resolve() or recording.resolve() in out.resolve().parents:
        raise InputError("the output folder must not be inside the recording", file=out)
    check_output_folder(out, force)          # after: "use --force" must not be said of the recording
    with _bar(progress_factory, "load"):
        rec = Recording.load(recording, skip=REPORT_STREAMS)      # the report stage reads them itself
    outcomes = []
    relative = os.path.relpath(recording.resolve(), out.resolve())   # stays valid when both move together
    with atomic_dir(out, overwrite=force) as work, _long_lived() as settle:
        if out.exists():
            shutil.copytree(out, work, dirs_exist_ok=True)
        ctx = Context(Path(recorded_as or recording).resolve(), work, recording=rec,
                      stroke_model=None if stroke_model is None else str(stroke_model), stages=tuple(stages))
        for name in stages:
            settle()
            start = time.perf_counter()
            with _bar(progress_factory, name) as ctx.progress:
                try:
                    outcome = StageOutcome(name, "done", _RUNNERS[name](ctx))
                except Skip as why:
                    outcome = StageOutcome(name, "skipped", str(why))
            outcome.seconds = round(time.perf_counter() - start, 3)
            log.info("%s: %s %s (%.1f s)", name, outcome.status, outcome.message, outcome.seconds)
            outcomes.append(outcome)
            _write_manifest(ctx, outcomes, relative)
    return outcomes


@contextlib.contextmanager
def _long_lived():
    """``settle()``: what is alive now (the stage libraries' modules, the recording, the outputs held
    for later stages) is frozen out of the cyclic collector (``gc.freeze``) until the block ends, and
    the heap the last stage freed is handed back to the OS (glibc ``malloc_trim``; the resident memory
    otherwise stays at that stage's peak, and the next stage's peak comes on top of it).

    The libraries the stages import hold ~250 000 objects (numpy, scipy, sklearn, numba, matplotlib);
    every full collection scanned them all again (≈ 0.5 s of a 10-minute session's ``process``).
    Objects created later are collected as usual; the block unfreezes on the way out unless the
    caller had frozen objects itself."""
    from mocap.base import release_freed_memory

    def settle():
        release_freed_memory()      # the last stage's freed temporaries back to the OS (~100-150 MB an hour)
        gc.freeze()

    frozen_before = gc.get_freeze_count()
    try:
        yield settle
    finally:
        if not frozen_before:
            gc.unfreeze()


@contextlib.contextmanager
def _bar(factory: Callable | None, name: str):
    """The step's progress callback from ``factory`` (or None), closed when the step ends."""
    progress = factory(name) if factory else None
    try:
        yield progress
    finally:
        getattr(progress, "close", lambda: None)()


def _write_manifest(ctx: Context, outcomes: list, relative: str) -> None:
    manifest = {"recording": str(ctx.recording_path), "recording_relative": relative,
                "stages": [asdict(o) for o in outcomes]}
    write_text(ctx.work / "process.json", json.dumps(manifest, indent=2) + "\n")
