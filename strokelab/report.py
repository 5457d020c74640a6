"""The HTML report of an output folder: one self-contained page (figures embedded) plus the PNGs.

The report only arranges figures that the stages draw (``<stage>/plots.py``) and tabulates the
metrics; it computes nothing a stage does not already offer.
"""
from __future__ import annotations

import base64
import html
import io
import json
import logging
import re
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from mocap.atomic import write_bytes, write_text
from mocap.recording import Recording

log = logging.getLogger("strokelab")

SECTIONS = ("Recording", "Fusion", "Stopping detector", "Segments", "Patterns", "Replay", "Metrics")
"""Section titles, in page order (tests look for them)."""


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


class _Page:
    def __init__(self, out: Path):
        self.out = out
        self.parts: list[str] = []
        self.figures: list[str] = []

    def section(self, title: str, note: str = "") -> None:
        anchor = title.lower().replace(" ", "-")
        self.parts.append(f'<section id="{anchor}"><h2>{html.escape(title)}</h2>')
        if note:
            self.parts.append(f"<p>{html.escape(note)}</p>")

    def end(self) -> None:
        self.parts.append("</section>")

    def figure(self, name: str, fig: Figure, caption: str) -> None:
        data = _png(fig)
        write_bytes(self.out / "figures" / f"{name}.png", data)
        self.figures.append(name)
        b64 = base64.b64encode(data).decode("ascii")
        self.parts.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{b64}">'
                          f"<figcaption>{html.escape(caption)}</figcaption></figure>")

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
        self.parts.append(f'<p class="missing">{html.escape(why)}</p>')


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#1d1d1f;line-height:1.45}
h1{font-size:1.7em;margin-bottom:.2em} h2{border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:1.8em}
nav a{margin-right:1em} figure{margin:1em 0} img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{color:#555;font-size:.9em} table{border-collapse:collapse;margin:.5em 0}
th,td{border:1px solid #ddd;padding:.3em .7em;text-align:left;font-variant-numeric:tabular-nums}
th{background:#f6f6f6;font-weight:600} tr.group th{background:#e8eef7} .missing{color:#8a6d3b;background:#fcf8e3;padding:.4em .7em}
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
    "innovations.nis_per_dof": "NIS per degree of freedom (≈ 1 when consistent)",
    "innovations.nis_within_95": "fraction of NIS within the 95 % bound",
    "gating.rejected": "optical observations gated out", "gating.rejected_fraction": "gated fraction",
    "clipped.samples": "clipped IMU samples", "biases.gyro_rad_s": "gyro bias (rad/s, sensor frame)",
    "biases.accel_m_s2": "accelerometer bias (m/s², sensor frame)",
    "timing.realtime_factor_cpu": "speed (× real time, CPU)",
}
"""fusion.json keys shown in the metrics table, with their labels."""


def build_report(out: str | Path, recording: Recording | None = None, detector=None) -> Path:
    """Write ``out/report.html`` and ``out/figures/*.png`` from the outputs in ``out``.

    Parameters
    ----------
    out : str or Path
        An output folder of ``strokelab process`` (any subset of its files).
    recording : Recording, optional
        The recording it came from; read from ``out/process.json`` when not given.
    detector : segment.StoppingDetector, optional
        The detector the segment stage fitted on ``out/trajectory.csv``; refitted when not given.

    Returns
    -------
    Path
        The report file.
    """
    out = Path(out)
    if recording is None:
        manifest = out / "process.json"
        if manifest.is_file():
            info = json.loads(manifest.read_text())
            for path in (out / info.get("recording_relative", ""), Path(info.get("recording", ""))):
                if info.get("recording") and (path / "session.json").is_file():
                    recording = Recording.load(path)
                    break
    page = _Page(out)
    metrics: list = []
    _recording_section(page, recording)
    trajectory = _fusion_section(page, out, recording, metrics)
    _segment_sections(page, out, recording, trajectory, metrics, detector)
    _patterns_section(page, out, metrics)
    _replay_section(page, out, metrics)
    page.section("Metrics")
    page.table(metrics) if metrics else page.missing("no metrics: nothing was processed")
    page.end()
    title = f"strokelab report — {recording.path.name if recording is not None and recording.path else out.name}"
    nav = "".join(f'<a href="#{s.lower().replace(" ", "-")}">{s}</a>' for s in SECTIONS)
    doc = (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
           f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{html.escape(title)}</title>"
           f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1><nav>{nav}</nav>"
           + "".join(page.parts) + "</body></html>\n")
    return write_text(out / "report.html", doc)


def _recording_section(page: _Page, rec: Recording | None) -> None:
    from mocap.plots import plot_recording_overview

    page.section("Recording")
    if rec is None:
        page.missing("recording not available")
        page.end()
        return
    rows = [("folder", rec.path)]
    for role, frame in rec.streams.items():
        t = frame["t"] if "t" in frame else None
        span = f", {t.iloc[0]:.2f}–{t.iloc[-1]:.2f} s" if t is not None and len(t) else ""
        rows.append((role, f"{len(frame)} rows{span}"))
    rows.append(("cameras", ", ".join(rec.rig.camera_names) or "none"))
    page.table(rows)
    page.figure("recording", plot_recording_overview(rec), "IMU magnitudes and optical observations over time.")
    page.end()


def _fusion_section(page: _Page, out: Path, rec, metrics: list):
    from mocap.trajectory import Trajectory

    page.section("Fusion", "Kalman fusion of the IMU with the optical stream (paper Fig. 5).")
    path = out / "trajectory.csv"
    if not path.is_file():
        page.missing("no trajectory.csv (fusion skipped: see process.json)")
        page.end()
        return None
    fused = Trajectory.read_csv(path)
    curves = {"fused": fused}
    truth = None
    if rec is not None:
        from mocap.plots import plot_fusion
        try:
            from mocap.fusion import fuse
            if rec.optical_kind is not None:
                curves["optical"] = fuse(rec, mode="optical").trajectory
            if rec.imu is not None:
                curves["inertial"] = _inertial_window(rec, fused)
        except Exception as exc:  # noqa: BLE001 - a comparison curve is optional
            log.warning("report: comparison curves unavailable (%s)", exc)
        if rec.truth is not None:
            truth = Trajectory.from_frame(rec.truth)
            curves["truth"] = truth
        page.figure("fusion", plot_fusion(curves), "Position per axis: optical-only, inertial-only (integrated "
                    "from the fused state at the window start), fused, and truth where present.")
    info_path = out / "fusion.json"
    if info_path.is_file():
        info = dict(_flatten(json.loads(info_path.read_text())))
        for key, label in FUSION_METRICS.items():
            if key in info:
                metrics.append(("Fusion diagnostics", label, _fmt(info[key])))
        metrics.append(("Fusion diagnostics", "optical gaps", len(info.get("optical_gaps", []))))
    if truth is not None:
        from mocap.evaluation import trajectory_errors
        for name, tr in curves.items():
            if name in ("truth", "inertial"):
                continue
            for k, v in trajectory_errors(tr, truth).items():
                metrics.append(("Fusion against truth (RMSE)", f"{name}: {_ERROR_LABELS.get(k, k)}", _fmt(v)))
    page.end()
    return fused


def _inertial_window(rec, fused):
    """Inertial-only integration over the plot window, started from the fused state."""
    from mocap.strapdown import integrate

    moving = np.flatnonzero(fused.speed > 0.5)
    t0 = fused.t[moving[0]] - 0.5 if len(moving) else fused.t[0]
    imu = rec.imu
    sel = (imu["t"] >= t0) & (imu["t"] <= t0 + 4.0)
    part = imu[sel]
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
    page.section("Stopping detector", "Univariate marginals of the two Gaussian classes (paper Fig. 7).")
    seg_path = out / "segments.csv"
    segments = pd.read_csv(seg_path) if seg_path.is_file() else None
    if trajectory is not None:
        from segment.features import speed_features
        from segment.plots import plot_class_marginals
        if detector is None:
            from segment.segmentation import segment_trajectory
            _, detector = segment_trajectory(trajectory)
        page.figure("marginals", plot_class_marginals(detector, speed_features(trajectory, angular=True)),
                    "Static and dynamic class marginals of the features [|v_t|, |v_t-1|, |v_t|-|v_t-1|] and the angular speed |ω_t|.")
    else:
        page.missing("no trajectory: the detector ran on IMU features" if segments is not None else "not run")
    page.end()
    page.section("Segments", "Paddle speed with the detected strokes shaded (paper Fig. 8).")
    if segments is None:
        page.missing("no segments.csv")
        page.end()
        return None
    metrics.append(("Segmentation", "strokes detected", len(segments)))
    if len(segments):
        metrics.append(("Segmentation", "mean stroke duration (s)", _fmt(float(segments["duration"].mean()))))
        unit = "m/s" if trajectory is not None else "rad/s, gyro norm: IMU-only segmentation"
        metrics.append(("Segmentation", f"mean peak speed ({unit})", _fmt(float(segments["peak_speed"].mean()))))
    truth_strokes = rec.strokes if rec is not None else None
    if trajectory is not None:
        from segment.plots import plot_speed_segments
        page.figure("segments", plot_speed_segments(trajectory, segments, truth_strokes),
                    "Speed of the paddle centre; shaded: detected strokes; ticks: truth where present.")
    if truth_strokes is not None and len(segments):
        from segment.segmentation import score_segments
        for k, v in score_segments(segments, truth_strokes).items():
            metrics.append(("Segmentation against truth", re.sub(r"_(ms|s)$", r" (\1)", k).replace("_", " "), _fmt(v)))
    page.end()
    if "stroke_type" in segments.columns:
        _stroke_type_section(page, out, rec, trajectory, segments, metrics)
    return segments


def _patterns_section(page: _Page, out: Path, metrics: list) -> None:
    page.section("Patterns", "Raw strokes beside the learned patterns with their knots (paper Fig. 9).")
    pj, sn = out / "patterns.json", out / "strokes.npz"
    if not (pj.is_file() and sn.is_file()):
        page.missing("no patterns.json")
        page.end()
        return
    from patterns.patternset import PatternSet
    from patterns.plots import plot_explained_variance, plot_strokes_vs_patterns
    from segment.strokes import StrokeSet
    ps, strokes = PatternSet.load(pj), StrokeSet.load(sn)
    page.figure("patterns", plot_strokes_vs_patterns(strokes, ps), "Left: raw strokes; right: patterns, knots marked.")
    page.figure("explained_variance", plot_explained_variance(ps), "PCA explained variance of the stroke set.")
    metrics.append(("Patterns", "patterns", len(ps.patterns)))
    page.end()


def _replay_section(page: _Page, out: Path, metrics: list) -> None:
    page.section("Replay", "The representative pattern replayed on the simulated humanoid arm (paper Fig. 10).")
    rp = out / "replay.csv"
    if not rp.is_file():
        page.missing("no replay.csv")
        page.end()
        return
    from playback.plots import plot_tracking, plot_stills
    from playback.replay import Replay
    rep = Replay.load(out)
    try:
        page.figure("replay_stills", plot_stills(rep), "Stills of the replay (pybullet TinyRenderer).")
    except Exception as exc:  # noqa: BLE001 - stills need the renderer; the numbers do not
        page.missing(f"stills unavailable: {exc}")
    page.figure("replay_tracking", plot_tracking(rep), "Paddle tracking error and arm–body distance over time.")
    frame = rep.to_frame()
    metrics.append(("Replay", "paddle position RMSE (mm)", _fmt(float(np.sqrt(np.mean(frame["pos_err"] ** 2)) * 1e3))))
    metrics.append(("Replay", "paddle orientation RMSE (deg)",
                    _fmt(float(np.rad2deg(np.sqrt(np.mean(frame["rot_err"] ** 2)))))))
    metrics.append(("Replay", "minimum arm–body distance (m)", _fmt(float(frame["body_dist"].min()))))
    page.end()


def _stroke_type_section(page: _Page, out: Path, rec, trajectory, segments, metrics: list) -> None:
    """Strokes coloured by type (segment --stroke-model), and the confusion matrix where labels exist."""
    import numpy as np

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
