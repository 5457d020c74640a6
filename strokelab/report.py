"""The HTML report of an output folder: one self-contained page (figures embedded) plus the PNGs.

The report only arranges figures that the stages draw (``<stage>/plots.py``) and tabulates the
metrics; it computes nothing a stage does not already offer. A section appears only when it has
something to show; the sections left out are listed at the top, with the reason (the stage's own
message in process.json where it skipped).
"""
from __future__ import annotations

import base64
import html
import io
import json
import logging
import re
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from mocap.base import write_bytes, write_text
from mocap.io import Recording
from mocap.plotting import FAST_RC, thin_ticks

from .fusion_notes import NIS_CONSISTENT  # noqa: F401 (the report's, public)
from .fusion_notes import consistency_note as _consistency_note, nis_verdict as _nis_verdict

log = logging.getLogger("strokelab")

SECTIONS = ("Recording", "Fusion", "Stopping detector", "Segments", "Patterns", "Replay", "Metrics")
"""Section titles, in page order (a recording with every input shows them all; tests look for them)."""

FIGURES = frozenset({"recording", "fusion", "marginals", "segments", "patterns", "explained_variance",
                     "replay_stills", "replay_tracking", "predictions"})
"""The figures the report draws (``figures/<name>.png``); one whose input is missing is not left behind."""

STILL_SIZE = {"width": 320, "height": 240}
"""Pixels of a replay still: the size it is shown at in the stills figure (4 at 3.1 × 2.2 in, 110 dpi)."""

_STAGE_OF = {"Fusion": "fuse", "Stopping detector": "segment", "Segments": "segment", "Patterns": "learn",
             "Replay": "replay"}
"""The pipeline stage whose outputs a section shows."""


def _png(fig: Figure) -> bytes:
    thin_ticks(fig)
    buf = io.BytesIO()
    # zlib level 3: the same pixels, 10 % less encoding time than level 6 for 9 % more bytes
    fig.savefig(buf, format="png", dpi=110, pil_kwargs={"compress_level": 3})
    return buf.getvalue()


def _anchor(title: str) -> str:
    return title.lower().replace(" ", "-")


class _Page:
    """The page being built: sections in order, the figures written, and the sections left out."""

    def __init__(self, out: Path, manifest: dict | None = None):
        self.out = out
        self.parts: list[str] = []
        self.figures: list[str] = []
        self.titles: list[str] = []
        self.absent: list[tuple] = []
        self.stages = {s["stage"]: s for s in (manifest or {}).get("stages", [])}

    def section(self, title: str, note: str = "") -> None:
        self.titles.append(title)
        self.parts.append(f'<section id="{_anchor(title)}"><h2>{html.escape(title)}</h2>')
        if note:
            self.paragraph(note)

    def end(self) -> None:
        self.parts.append("</section>")

    def paragraph(self, text: str, cls: str = "") -> None:
        attr = f' class="{cls}"' if cls else ""
        self.parts.append(f"<p{attr}>{html.escape(text)}</p>")

    def leave_out(self, title: str, why: str) -> None:
        """Record that section ``title`` has no data (``why``; the stage's own reason when it skipped)."""
        stage = self.stages.get(_STAGE_OF.get(title, ""), {})
        if stage.get("status") == "skipped" and stage.get("message"):
            why = f"{stage['stage']} skipped: {stage['message']}"
        self.absent.append((title, why))

    def figure(self, name: str, fig: Figure | None, caption: str) -> None:
        if fig is None:
            return
        data = _png(fig)
        write_bytes(self.out / "figures" / f"{name}.png", data)
        self.figures.append(name)
        b64 = base64.b64encode(data).decode("ascii")
        self.parts.append(f'<figure id="fig-{name}"><img alt="{html.escape(caption)}" '
                          f'src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)}</figcaption></figure>')

    def table(self, rows: list) -> None:
        """Rows of ``(name, value)``, or ``(group, name, value)`` shown under group headings."""
        body, group = [], None
        for row in rows:
            if len(row) == 3:
                if row[0] != group:
                    group = row[0]
                    body.append(f'<tr class="group"><th colspan="2">{html.escape(str(group))}</th></tr>')
                row = row[1:]
            body.append(f"<tr><th>{html.escape(str(row[0]))}</th><td>{html.escape(str(row[1]))}</td></tr>")
        self.parts.append(f"<table>{''.join(body)}</table>")

    def missing(self, why: str) -> None:
        self.paragraph(why, "missing")


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#1d1d1f;line-height:1.45}
h1{font-size:1.7em;margin-bottom:.2em} .warnings{background:#fff4e5;border:1px solid #f0a040;padding:.4em .8em} h2{border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:1.8em}
nav a{margin-right:1em} figure{margin:1em 0} img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{color:#555;font-size:.9em} table{border-collapse:collapse;margin:.5em 0}
th,td{border:1px solid #ddd;padding:.3em .7em;text-align:left;font-variant-numeric:tabular-nums}
th{background:#f6f6f6;font-weight:600} tr.group th{background:#e8eef7} .missing{color:#8a6d3b;background:#fcf8e3;padding:.4em .7em}
.absent{color:#555;font-size:.9em;margin-top:.8em} .absent ul{margin:.2em 0} .note{background:#f3f6fa;padding:.4em .7em}
"""


def _fmt(x, digits=3):
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(str(_fmt(v, digits)) for v in x) + "]"
    if isinstance(x, (float, np.floating)):
        return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"
    return x


_ERROR_LABELS = {"position_mm": "position (mm)", "orientation_deg": "orientation (deg)",
                 "velocity_mps": "velocity (m/s)", "angular_velocity_dps": "angular velocity (deg/s)"}

FUSION_METRICS = {
    "mode": "mode", "measurement": "optical measurement",
    "innovations.nis_per_dof": "NIS per degree of freedom (≈ 1 when the noise model is right; see Fusion)",
    "innovations.nis_within_95": "fraction of NIS within the 95 % χ² interval (≈ 0.95 when right)",
    "gating.rejected": "optical observations gated out", "gating.rejected_fraction": "gated fraction",
    "clipped.samples": "clipped IMU samples", "biases.gyro_rad_s": "gyro bias (rad/s, sensor frame)",
    "biases.accel_m_s2": "accelerometer bias (m/s², sensor frame)",
    "timing.realtime_factor_cpu": "speed (× real time, CPU)",
}
"""fusion.json keys shown in the metrics table, with their labels."""

def build_report(out: str | Path, recording: Recording | None = None, detector=None, observations=None,
                 trajectory=None, checked_observations=None, patterns=None, strokes=None, optical=None) -> Path:
    """Write ``out/report.html`` and ``out/figures/*.png`` from the outputs in ``out``.

    Parameters
    ----------
    out : str or Path
        An output folder of ``strokelab process`` (any subset of its files).
    recording : Recording, optional
        The recording it came from; read from ``out/process.json`` when not given.
    detector : segment.StoppingDetector, optional
        The detector the segment stage fitted on ``out/trajectory.csv``; refitted when not given.
    observations : mocap.optical.OpticalObservations, optional
        The recording's optical observations as the fuse stage tracked them (the optical-only
        comparison curve is computed from them instead of tracking the whole session again).
    trajectory : mocap.base.Trajectory, optional
        ``out/trajectory.csv`` as the fuse stage holds it in memory (not parsed again); read from
        the file when not given. Ignored when the file does not exist.
    checked_observations : mocap.optical.OpticalObservations, optional
        ``observations`` after the fuse stage's camera check (``FusionResult.checked_observations``):
        the optical-only curve is their :func:`mocap.optical.optical_trajectory`, as ``fuse`` in mode
        optical would make it, without checking the cameras again.
    patterns, strokes : patterns.PatternSet, segment.strokes.StrokeSet, optional
        ``out/patterns.json`` and ``out/strokes.npz`` as the learn and segment stages hold them in
        memory (not read again); read from the files when not given. Ignored when a file does not exist.
    optical : mocap.base.Trajectory, optional
        The optical-only curve made from the checked observations (the pipeline's fuse stage), in their place.

    Returns
    -------
    Path
        The report file. Only sections with data appear; the others are listed, with the reason,
        under "Not in this report" at the top of the page.
    """
    import matplotlib as mpl

    out = Path(out)
    manifest = _read_manifest(out)
    if recording is None:
        recording = _recording_from_manifest(out, manifest)
    recording, detected = _with_detected_blobs(recording, out)
    page = _Page(out, manifest)
    metrics: list = []
    with mpl.rc_context(FAST_RC):                   # the figures are drawn once each
        _recording_section(page, recording, detected)
        trajectory = _fusion_section(page, out, recording, metrics, observations, trajectory,
                                     checked_observations if optical is None else optical)
        _segment_sections(page, out, recording, trajectory, metrics, detector)
        _patterns_section(page, out, metrics, patterns, strokes)
        _replay_section(page, out, metrics)
        _predictions_section(page, out, metrics)
    if metrics:
        page.section("Metrics")
        page.table(metrics)
        page.end()
    else:
        page.leave_out("Metrics", "nothing was processed")
    title = f"strokelab report — {recording.path.name if recording is not None and recording.path else out.name}"
    nav = "".join(f'<a href="#{_anchor(s)}">{s}</a>' for s in page.titles)
    doc = (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
           f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{html.escape(title)}</title>"
           f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1><nav>{nav}</nav>"
           + _warnings_list(out) + _absent_list(page.absent) + "".join(page.parts) + "</body></html>\n")
    for name in FIGURES - set(page.figures):      # a figure of an earlier run whose input is gone
        (out / "figures" / f"{name}.png").unlink(missing_ok=True)
    return write_text(out / "report.html", doc)


def _warnings_list(out: Path) -> str:
    """fusion.json's ``warnings`` (estimates not identified, corrections applied, failed checks)
    as a box at the top of the page; empty when there are none."""
    try:
        warnings = json.loads((out / "fusion.json").read_text()).get("warnings") or []
    except (OSError, ValueError, AttributeError):
        return ""
    items = "".join(f"<li><code>{html.escape(str(w.get('code')))}</code>: {html.escape(str(w.get('message')))}</li>"
                    for w in warnings if isinstance(w, dict))
    return f'<div class="warnings"><b>Fusion warnings</b><ul>{items}</ul></div>' if items else ""


def _read_manifest(out: Path) -> dict | None:
    path = out / "process.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def _recording_from_manifest(out: Path, manifest: dict | None) -> Recording | None:
    if not manifest or not manifest.get("recording"):
        return None
    for path in (out / manifest.get("recording_relative", ""), Path(manifest["recording"])):
        if (path / "session.json").is_file():
            return Recording.load(path.resolve())
    return None


def _with_detected_blobs(rec: Recording | None, out: Path) -> tuple:
    """``(rec, detected)``: a frames-only recording gets the blobs the fuse stage detected (OUT/markers.csv)."""
    path = out / "markers.csv"
    if rec is None or not path.is_file() or "markers" in rec.session.get("files", {}):
        return rec, False
    if rec.optical_kind is None:
        rec = replace(rec, streams={**rec.streams, "markers": pd.read_csv(path)})
    return rec, rec.optical_kind == "markers"


def _absent_list(absent: list) -> str:
    if not absent:
        return ""
    items = "".join(f"<li><b>{html.escape(t)}</b>: {html.escape(why)}</li>" for t, why in absent)
    return f'<div id="not-shown" class="absent">Not in this report (no data):<ul>{items}</ul></div>'


def _recording_section(page: _Page, rec: Recording | None, detected: bool) -> None:
    from mocap.plots import plot_recording_overview

    if rec is None:
        page.leave_out("Recording", "recording not available (pass --recording)")
        return
    page.section("Recording")
    rows = [("folder", rec.path)]
    for role, frame in rec.streams.items():
        t = frame["t"] if "t" in frame else None
        span = f", {t.iloc[0]:.2f}–{t.iloc[-1]:.2f} s" if t is not None and len(t) else ""
        label = f"{role} (detected in frames/ → OUT/markers.csv)" if role == "markers" and detected else \
            _ROLE_LABELS.get(role, role)
        rows.append((label, f"{len(frame)} rows{span}"))
    rows += [(f"frames/{cam}/", f"{len(times)} images") for cam, times in rec.frames.items()]
    if rec.rig.camera_names:
        rows.append(("cameras", ", ".join(rec.rig.camera_names)))
    page.table(rows)
    streams = [name for name, present in (("IMU magnitudes", rec.imu is not None),
                                           (_OPTICAL_CAPTION.get(rec.optical_kind, ""), rec.optical_kind))
               if present]
    caption = f"{' and '.join(streams)} over time (one panel per stream the recording has)."
    page.figure("recording", plot_recording_overview(rec, detected=detected), caption[0].upper() + caption[1:])
    page.end()


_ROLE_LABELS = {"strokes": "labelled strokes", "truth": "truth (paddle pose)"}

_OPTICAL_CAPTION = {"markers": "IR blobs per camera frame", "markers3d": "labelled 3-D markers per frame",
                    "poses": "optical pose sample interval"}


def _fusion_section(page: _Page, out: Path, rec, metrics: list, observations=None, fused=None, checked=None):
    from mocap.base import Trajectory

    path = out / "trajectory.csv"
    if not path.is_file():
        page.leave_out("Fusion", "no trajectory.csv")
        return None
    fused = fused if fused is not None else Trajectory.read_csv(path)
    info_path = out / "fusion.json"
    info = json.loads(info_path.read_text(encoding="utf-8")) if info_path.is_file() else {}
    mode = info.get("mode", "fused" if rec is None or rec.imu is not None else "optical")
    page.section("Fusion", "Kalman fusion of the IMU with the optical stream (paper Fig. 5)." if mode == "fused"
                 else f"Paddle trajectory from the {mode} stream alone (mode {mode}: no other stream to fuse with).")
    curves = _fusion_curves(rec, fused, mode, observations, checked)
    _fusion_figure(page, curves, fused)
    note = _consistency_note(info)
    if note:
        page.paragraph(note, "note")
    flat = dict(_flatten(info))
    for key, label in FUSION_METRICS.items():
        if key in flat:
            metrics.append(("Fusion diagnostics", label, _fmt(flat[key])))
    if flat.get("innovations.nis_per_dof") is not None:
        metrics.append(("Fusion diagnostics", "noise model (from the NIS)", _nis_verdict(flat["innovations.nis_per_dof"])[0]))
    if info:
        metrics.append(("Fusion diagnostics", "optical gaps", len(info.get("optical_gaps", []))))
    truth = curves.get("truth")
    if truth is not None:
        from mocap.base import trajectory_errors
        for name, tr in curves.items():
            if name in ("truth", "inertial"):
                continue
            for k, v in trajectory_errors(tr, truth).items():
                metrics.append(("Fusion against truth (RMSE)", f"{name}: {_ERROR_LABELS.get(k, k)}", _fmt(v)))
    page.end()
    return fused


def _fusion_curves(rec, fused, mode: str, observations=None, checked=None) -> dict:
    """The estimates to compare: trajectory.csv under its mode's name, the others where the recording
    allows (the optical-only one from ``observations`` when given, as ``fuse`` would track them, or
    from ``checked``, the observations after fuse's camera check, directly, or ``checked`` itself: a Trajectory)."""
    from mocap.plots import fusion_window
    from mocap.base import Trajectory

    curves = {"fused" if mode == "fused" else mode: fused}
    if rec is None:
        return curves
    if mode == "fused":
        try:
            if isinstance(checked, Trajectory):
                curves["optical"] = checked
            elif checked is not None:
                from mocap.optical import optical_trajectory
                curves["optical"] = optical_trajectory(checked)
            elif rec.optical_kind is not None:
                from mocap.fusion import fuse
                curves["optical"] = fuse(rec, mode="optical", observations=observations).trajectory
            if rec.imu is not None:
                curves["inertial"] = _inertial_window(rec, fused, fusion_window(fused))
        except Exception as exc:  # noqa: BLE001 - a comparison curve is optional
            log.warning("report: comparison curves unavailable (%s)", exc)
    if rec.truth is not None:
        curves["truth"] = Trajectory.from_frame(rec.truth)
    return curves


_CURVE_CAPTION = {"optical": "optical-only", "inertial": "inertial-only (integrated from the fused state at the "
                  "window start)", "fused": "fused", "truth": "truth"}


def _fusion_figure(page: _Page, curves: dict, fused) -> None:
    from mocap.plots import fusion_window, plot_fusion

    window = fusion_window(fused)
    names = [_CURVE_CAPTION.get(k, k) for k in ("optical", "inertial", "fused", "truth") if k in curves]
    span = f"{window[1] - window[0]:.1f} s of {fused.duration:.0f} s" if fused.duration >= 10 else \
        f"{window[1] - window[0]:.1f} s of {fused.duration:.1f} s"
    errors = "; below, the error of each against truth (log scale)" if "truth" in curves and len(curves) > 1 else ""
    page.figure("fusion", plot_fusion(curves, window),
                f"Position per axis (world frame): {', '.join(names)}. Shows {span} "
                f"({window[0]:.2f}–{window[1]:.2f} s, from just before the first motion){errors}.")


def _inertial_window(rec, fused, window: tuple):
    """Inertial-only integration over ``window`` (s), started from the fused state at its start."""
    from mocap.inertial import integrate

    imu = rec.imu
    part = imu[(imu["t"] >= window[0]) & (imu["t"] <= window[1])]
    start = fused.interpolate(np.array([part["t"].iloc[0]]))
    mount = rec.rig.paddle
    return integrate(part["t"].to_numpy(), part[["gx", "gy", "gz"]].to_numpy(), part[["ax", "ay", "az"]].to_numpy(),
                     start.p[0], start.v[0], start.q[0], rec.rig.gravity, mount.imu_position, mount.imu_quaternion)


def _flatten(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _segment_sections(page: _Page, out: Path, rec, trajectory, metrics: list, detector=None):
    seg_path = out / "segments.csv"
    segments = pd.read_csv(seg_path) if seg_path.is_file() else None
    if segments is None:
        page.leave_out("Stopping detector", "no segments.csv")
        page.leave_out("Segments", "no segments.csv")
        return None
    imu_only = trajectory is None
    if imu_only and (rec is None or rec.imu is None):
        page.leave_out("Stopping detector", "no trajectory and no IMU stream to show the features of")
    else:
        _marginals_figure(page, rec, trajectory, detector)
    source = ("the IMU features (gyro norm; no optical stream, so no paddle trajectory)" if imu_only
              else "the paddle speed")
    page.section("Segments", f"Strokes cut from {source} by the stopping detector (paper Fig. 8).")
    metrics.append(("Segmentation", "strokes detected", len(segments)))
    if len(segments):
        metrics.append(("Segmentation", "mean stroke duration (s)", _fmt(float(segments["duration"].mean()))))
        unit = "rad/s, gyro norm: IMU-only segmentation" if imu_only else "m/s"
        metrics.append(("Segmentation", f"mean peak speed ({unit})", _fmt(float(segments["peak_speed"].mean()))))
    truth_strokes = rec.strokes if rec is not None else None
    _segments_figure(page, rec, trajectory, segments, truth_strokes)
    if truth_strokes is not None and len(segments):
        from segment.segmentation import score_segments
        for k, v in score_segments(segments, truth_strokes).items():
            metrics.append(("Segmentation against truth", re.sub(r"_(ms|s)$", r" (\1)", k).replace("_", " "), _fmt(v)))
    page.end()
    if "stroke_type" in segments.columns:
        _stroke_type_section(page, out, rec, trajectory, segments, metrics)
    return segments


def _marginals_figure(page: _Page, rec, trajectory, detector) -> None:
    """The stopping detector's class marginals, on the speed features or (IMU only) the IMU features."""
    from segment.plots import plot_class_marginals

    if trajectory is not None:
        from segment.features import speed_features
        if detector is None:
            from segment.segmentation import segment_trajectory
            detector = segment_trajectory(trajectory, n=None).detector
        X, names = speed_features(trajectory, angular=True), None
        what = "[|v_t|, |v_t-1|, |v_t|-|v_t-1|] and the angular speed |ω_t|"
    else:
        from segment.features import IMU_FEATURES, imu_features
        from segment.segmentation import segment_imu
        detector = segment_imu(rec.imu, rec.rig.gravity).detector
        X, names = imu_features(rec.imu, rec.rig.gravity), IMU_FEATURES
        what = "of the IMU: [|ω_t|, |ω_t-1|, |ω_t|-|ω_t-1|] (gyro norm) and |f_t|-|g| (specific force minus gravity)"
    page.section("Stopping detector", "Univariate marginals of the two Gaussian classes (paper Fig. 7).")
    page.figure("marginals", plot_class_marginals(detector, X, feature_names=names),
                f"Static and dynamic class marginals of the features {what}; bottom row: zoom on the static class.")
    page.end()


def _segments_figure(page: _Page, rec, trajectory, segments, truth_strokes) -> None:
    from segment.plots import IMU_SIGNAL, plot_activity_segments, plot_speed_segments

    ticks = "; orange bars: true strokes" if truth_strokes is not None else ""
    if trajectory is not None:
        page.figure("segments", plot_speed_segments(trajectory, segments, truth_strokes),
                    f"Speed of the paddle centre; shaded: detected strokes; dotted: their peaks{ticks}.")
    elif rec is not None and rec.imu is not None:
        from segment.features import imu_features
        gyro = imu_features(rec.imu, rec.rig.gravity)[:, 0]
        page.figure("segments", plot_activity_segments(rec.imu["t"].to_numpy(), gyro, segments, truth_strokes,
                                                       **IMU_SIGNAL),
                    f"Gyro norm |ω| (rad/s) the strokes were cut from; shaded: detected strokes; dotted: their "
                    f"peaks{ticks}.")
    else:
        page.missing("no trajectory and no IMU stream to plot the strokes on")


def _patterns_section(page: _Page, out: Path, metrics: list, ps=None, strokes=None) -> None:
    pj, sn = out / "patterns.json", out / "strokes.npz"
    if not (pj.is_file() and sn.is_file()):
        page.leave_out("Patterns", "no patterns.json" if sn.is_file() else "no strokes.npz")
        return
    from patterns.patternset import PatternSet
    from patterns.plots import plot_explained_variance, plot_strokes_vs_patterns, spread_indices
    from segment.strokes import StrokeSet
    page.section("Patterns", "Raw strokes beside the learned patterns with their knots (paper Fig. 9).")
    ps = ps if ps is not None else PatternSet.load(pj)
    strokes = strokes if strokes is not None else StrokeSet.load(sn)
    total = min(len(strokes), len(ps.patterns))
    idx = spread_indices(total, 4)
    ids = ", ".join(str(strokes.segment_ids[i]) for i in idx)
    shown = (f"{len(idx)} of the {total} strokes (segments {ids}, spread over the session)" if len(idx) < total
             else f"all {total} strokes")
    page.figure("patterns", plot_strokes_vs_patterns(strokes, ps, indices=idx),
                f"Left: {shown}, paddle origin in the world frame; right: their patterns, knots marked, ★ the "
                "hitting point.")
    page.figure("explained_variance", plot_explained_variance(ps), "PCA explained variance of the stroke set.")
    metrics.append(("Patterns", "patterns", len(ps.patterns)))
    page.end()


def _replay_section(page: _Page, out: Path, metrics: list) -> None:
    if not (out / "replay.csv").is_file():
        page.leave_out("Replay", "no replay.csv")
        return
    from playback.plots import plot_tracking, plot_stills
    from playback.robot import Arm, Replay, render_stills, still_indices
    page.section("Replay", "The representative pattern replayed on the simulated humanoid arm (paper Fig. 10).")
    rep = Replay.load(out)
    info = rep.info     # one arm for the stills' renderer and the tracking figure's joint limits
    arm = Arm(info["urdf"], info["base_position"], info["base_orientation"], info.get("paddle_link", "paddle"))
    with closing(arm):
        try:
            stills = render_stills(rep, arm=arm, **STILL_SIZE)
            page.figure("replay_stills", plot_stills(stills, rep.t[still_indices(rep)]),
                        "Stills of the replay (pybullet TinyRenderer).")
        except Exception as exc:  # noqa: BLE001 - stills need the renderer; the numbers do not
            page.missing(f"stills unavailable: {exc}")
        page.figure("replay_tracking", plot_tracking(rep, labels=("replayed pattern", ""), arm=arm),
                    "Paddle position and rotation tracking error, smallest joint-limit margin and arm–body distance "
                    "over time; dotted: the tracking targets (RMSE ≤ 2 mm, ≤ 1°) and the zero lines (a joint at its "
                    "limit, contact with the body).")
    frame = rep.to_frame()
    metrics.append(("Replay", "paddle position RMSE (mm)", _fmt(float(np.sqrt(np.mean(frame["pos_err"] ** 2)) * 1e3))))
    metrics.append(("Replay", "paddle orientation RMSE (deg)",
                    _fmt(float(np.rad2deg(np.sqrt(np.mean(frame["rot_err"] ** 2)))))))
    metrics.append(("Replay", "minimum arm–body distance (m)", _fmt(float(frame["body_dist"].min()))))
    page.end()


def _predictions_section(page: _Page, out: Path, metrics: list) -> None:
    """Hitting-plane predictions on recorded ball flights (``strokelab predict``), only when predictions.csv exists."""
    path = out / "predictions.csv"
    if not path.is_file():
        return
    from playback.plots import plot_predictions
    table = pd.read_csv(path)
    page.section("Predictions", "Where each recorded ball flight crosses the hitting plane, predicted from the "
                 "observations so far by the drag-aware predictor learning flight by flight (strokelab predict).")
    page.figure("predictions", plot_predictions(table), "Prediction error at the hitting plane against the time "
                "before the observed crossing (colour: flight).")
    scored = table.dropna(subset=["err_mm"])
    metrics.append(("Predictions", "flights / predictions", f"{table['flight'].nunique()} / {len(table)}"))
    for lead in (200, 50):
        near = scored[(scored["lead_ms"] - lead).abs() <= 10]
        if len(near):
            metrics.append(("Predictions", f"median error {lead} ± 10 ms before the crossing (mm)",
                            _fmt(float(near["err_mm"].median()))))
    page.end()


def _stroke_type_section(page: _Page, out: Path, rec, trajectory, segments, metrics: list) -> None:
    """Strokes coloured by type (segment --stroke-model), and the confusion matrix where labels exist."""
    from segment.plots import plot_stroke_types, plot_type_confusion
    from segment.stroke_model import type_accuracy

    page.section("Stroke types", "Strokes coloured by the stroke model's type; hatched: bouts rejected as no stroke.")
    rejected = pd.read_csv(out / "rejected.csv") if (out / "rejected.csv").is_file() else None
    if trajectory is not None:
        t, act, unit = trajectory.t, trajectory.speed, "m/s"
    elif rec is not None and rec.imu is not None:
        t = rec.imu["t"].to_numpy(dtype=float)
        act, unit = np.linalg.norm(rec.imu[["gx", "gy", "gz"]].to_numpy(dtype=float), axis=1), "rad/s"
    else:
        t = act = None
    if t is not None:
        page.figure("stroke_types", plot_stroke_types(t, act, segments, rejected, unit=unit),
                    "Activity signal; shaded: strokes by type; hatched: rejected bouts (rejected.csv).")
    metrics.append(("Stroke types", "strokes per type", ", ".join(
        f"{k} {v}" for k, v in segments["stroke_type"].value_counts().sort_index().items())))
    if rejected is not None:
        metrics.append(("Stroke types", "bouts rejected (no stroke)", len(rejected)))
    label = ((rec.session.get("play") or {}).get("stroke_type") if rec is not None else None)
    if label is not None and len(segments):
        pred = segments["stroke_type"].astype(str).to_numpy()
        names = sorted(set(pred) | {label})
        acc, m = type_accuracy(np.full(len(pred), label, dtype=object), pred, names)
        metrics.append(("Stroke types", f"right (session label {label})", _fmt(acc)))
        page.figure("type_confusion", plot_type_confusion(m, names),
                    f"Stroke types against the session's label play.stroke_type = {label}.")
    page.end()
