"""The end-to-end pipeline: recording → fuse → segment → learn → replay → report.

Each stage calls one stage API and writes the outputs its issue defines into the output folder.
The whole output folder is built under a temporary name and renamed at the end, so a failed run
(bad input, an internal error) leaves no half-written OUT behind.
"""
from __future__ import annotations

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

log = logging.getLogger("strokelab")

STAGES = ("fuse", "segment", "learn", "replay", "report")
"""Stage names, in the order they run."""


MAX_REPLAY_DURATION = 5.0
"""Longest pattern (s) the replay stage plays on the arm: strokes last 1–2 s (paper Fig. 8); longer
"strokes" are motion bouts of other recordings (e.g. the BROAD trials), whose frame is not the table's."""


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

    recording_path: Path
    work: Path
    recording: Recording | None = None
    trajectory: object = None
    fusion_info: dict | None = None
    segments: object = None
    detector: object = None  # the stopping detector fitted on the trajectory (not on IMU features)
    strokes: object = None
    patterns: object = None
    replay: object = None
    metrics: dict = field(default_factory=dict)
    progress: Callable | None = None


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
    result = fuse(rec, mode=mode, progress=ctx.progress)
    result.save(ctx.work)
    ctx.trajectory, ctx.fusion_info = result.trajectory, result.info
    for w in result.info.get("warnings", []):
        log.warning("fuse: %s: %s", w["code"], w["message"])
    return f"{detected}mode {mode}, {len(result.trajectory)} samples → trajectory.csv, fusion.json"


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
    from segment.resample import resample_strokes
    from segment.segmentation import segment_imu, segment_trajectory
    from mocap.base import write_csv
    from mocap.base import Trajectory

    if _earlier(ctx, "trajectory", "trajectory.csv", Trajectory.read_csv) is not None:
        ctx.segments, ctx.detector = segment_trajectory(ctx.trajectory)
        write_csv(ctx.work / "segments.csv", ctx.segments)
        if len(ctx.segments) == 0:
            return "no strokes found"
        ctx.strokes = resample_strokes(ctx.trajectory, ctx.segments)
        ctx.strokes.save(ctx.work / "strokes.npz")
        return f"{len(ctx.segments)} strokes → segments.csv, strokes.npz"
    rec = ctx.recording
    if rec.imu is None:
        raise Skip("no trajectory and no IMU stream")
    ctx.segments, _ = segment_imu(rec.imu, rec.rig.gravity)
    write_csv(ctx.work / "segments.csv", ctx.segments)
    return f"{len(ctx.segments)} strokes from IMU features → segments.csv (no strokes.npz: no paddle poses)"


def _stage_learn(ctx: Context) -> str:
    from patterns.patternset import learn
    from segment.strokes import StrokeSet

    if _earlier(ctx, "strokes", "strokes.npz", StrokeSet.load) is None:
        raise Skip("no strokes.npz (no paddle trajectory to learn from)")
    if len(ctx.strokes) < 3:
        raise Skip(f"only {len(ctx.strokes)} strokes: at least 3 are needed to learn patterns")
    ctx.patterns = learn(ctx.strokes)
    ctx.patterns.save(ctx.work / "patterns.json")
    return f"{len(ctx.patterns.patterns)} patterns → patterns.json"


def _stage_replay(ctx: Context) -> str:
    from patterns.patternset import PatternSet
    from playback.robot import desired_from_patterns, replay

    if _earlier(ctx, "patterns", "patterns.json", PatternSet.load) is None:
        raise Skip("no patterns.json")
    desired = desired_from_patterns(ctx.patterns, rate_hz=200.0)
    if desired.duration > MAX_REPLAY_DURATION:
        raise Skip(f"the representative pattern lasts {desired.duration:.1f} s: not a table-tennis stroke "
                   f"(the arm replays strokes of at most {MAX_REPLAY_DURATION:.0f} s)")
    ctx.replay = replay(desired, progress=ctx.progress)
    ctx.replay.save(ctx.work)
    return (f"representative pattern replayed at 200 Hz (time scale {ctx.replay.time_scale:.2f}) "
            "→ replay.csv, replay.json")


def _stage_report(ctx: Context) -> str:
    from .report import build_report

    path = build_report(ctx.work, recording=ctx.recording, detector=ctx.detector)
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
            progress_factory: Callable | None = None) -> list:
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
        ``progress_factory(stage_name)`` returns a progress callback for that stage.

    Returns
    -------
    list of StageOutcome
    """
    recording, out = Path(recording), Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out}: already exists (use --force to overwrite)")
    if out.resolve() == recording.resolve() or recording.resolve() in out.resolve().parents:
        raise InputError("the output folder must not be inside the recording", file=out)
    rec = Recording.load(recording)
    outcomes = []
    with atomic_dir(out, overwrite=force) as work:
        if out.exists():
            shutil.copytree(out, work, dirs_exist_ok=True)
        ctx = Context(recording.resolve(), work, recording=rec)
        for name in stages:
            ctx.progress = progress_factory(name) if progress_factory else None
            start = time.perf_counter()
            try:
                message = _RUNNERS[name](ctx)
                outcome = StageOutcome(name, "done", message)
            except Skip as why:
                outcome = StageOutcome(name, "skipped", str(why))
            outcome.seconds = round(time.perf_counter() - start, 3)
            log.info("%s: %s %s (%.1f s)", name, outcome.status, outcome.message, outcome.seconds)
            outcomes.append(outcome)
            _write_manifest(ctx, outcomes)
    return outcomes


def _write_manifest(ctx: Context, outcomes: list) -> None:
    relative = os.path.relpath(ctx.recording_path, ctx.work)
    manifest = {"recording": str(ctx.recording_path), "recording_relative": relative,
                "stages": [asdict(o) for o in outcomes]}
    write_text(ctx.work / "process.json", json.dumps(manifest, indent=2) + "\n")
