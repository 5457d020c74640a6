"""Figures of the mocap stage: recording overview and the fusion comparison (paper Fig. 5).

Every function returns a matplotlib Figure (Agg backend; nothing is shown or saved here).
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .base import rotations as quat
from .plotting import ENVELOPE_COLUMNS_PER_INCH, envelope, fixed_margins, minor_log_grid, plain_log_axis


_STYLE = {"optical": dict(color="tab:orange", lw=0.8, alpha=0.8),
          "inertial": dict(color="tab:green", lw=0.8, alpha=0.8),
          "fused": dict(color="tab:blue", lw=1.2),
          "truth": dict(color="black", lw=0.8, ls="--")}
_ORDER = ("optical", "inertial", "fused", "truth")

FUSION_WINDOW = 2.5
"""Length (s) of the default window of :func:`plot_fusion`: about one stroke, as in the paper's Fig. 5."""


def fusion_window(traj, length: float = FUSION_WINDOW, threshold: float = 0.3) -> tuple:
    """The default window of :func:`plot_fusion`: ``length`` s from just before the first motion.

    Parameters
    ----------
    traj : Trajectory
        Reference estimate (paddle origin, world frame).
    length : float
        Window length (s).
    threshold : float
        Speed (m/s) that counts as motion; the window opens ``threshold`` s before it (never
        before the first sample).

    Returns
    -------
    (float, float)
        Start and end time (s).
    """
    moving = np.flatnonzero(traj.speed > threshold)
    start = max(traj.t[moving[0]] - threshold, traj.t[0]) if len(moving) else traj.t[0]
    return float(start), float(start + length)


def plot_fusion(trajectories: dict, window: tuple | None = None) -> Figure:
    """Position per axis over one stroke for several estimates of the same paddle motion.

    Parameters
    ----------
    trajectories : dict of str → Trajectory
        E.g. ``{"optical": ..., "inertial": ..., "fused": ..., "truth": ...}``; any subset.
        Positions are the paddle origin in the world frame (m). The title names the estimates given.
    window : (float, float), optional
        Time window (s); default :func:`fusion_window` of the fused (or first) trajectory.

    Returns
    -------
    Figure
        Three rows of x, y, z position (mm; the axis limits follow the fused estimate, so a
        drifting inertial curve leaves the plot rather than flattening it) and, where truth is
        given with another estimate, rows of position error (mm) and orientation error (deg)
        against truth, log scale.
    """
    trajectories = {k: v for k, v in trajectories.items() if v is not None and len(v)}
    ref = trajectories.get("fused") or next(iter(trajectories.values()))
    window = fusion_window(ref) if window is None else window
    truth = trajectories.get("truth")
    rows = 5 if truth is not None and len(trajectories) > 1 else 3
    fig = Figure(figsize=(10, 1.9 * rows + 0.6))
    axes = fig.subplots(rows, 1, sharex=True)
    fixed_margins(fig, left=0.72, right=0.12, top=0.32, bottom=0.48, hspace=0.1)   # no layout pass per draw
    names = sorted(trajectories, key=lambda k: _ORDER.index(k) if k in _ORDER else len(_ORDER))
    parts = {name: trajectories[name].between(*window) for name in names}
    limits = parts.get("fused", parts.get("truth", next(iter(parts.values())))).p * 1e3
    for name, part in parts.items():
        for k, ax in enumerate(axes[:3]):
            ax.plot(part.t, part.p[:, k] * 1e3, label=name, **_STYLE.get(name, {}))
    for k, ax in enumerate(axes[:3]):
        lo, hi = limits[:, k].min(), limits[:, k].max()
        pad = max(0.15 * (hi - lo), 20.0)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{'xyz'[k]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", ncol=len(parts), fontsize=8)
    axes[0].set_title(f"Paddle position, world frame: {' vs '.join(names)}")
    if rows == 5:
        _plot_errors(axes[3], axes[4], parts, truth)
    axes[-1].set_xlabel("time (s)")
    return fig


def _plot_errors(ax_p, ax_q, parts: dict, truth) -> None:
    """Position (mm) and orientation (deg) error against ``truth`` of every other estimate, log scale."""
    for name, part in parts.items():
        if name == "truth" or not len(part):
            continue
        ref_part = truth.interpolate(part.t)
        style = _STYLE.get(name, {})
        ax_p.plot(part.t, np.linalg.norm(part.p - ref_part.p, axis=1) * 1e3, label=name, **style)
        ax_q.plot(part.t, np.rad2deg(quat.angle_between(part.q, ref_part.q)), label=name, **style)
    for ax, label in ((ax_p, "position error (mm)"), (ax_q, "orientation error (deg)")):
        ax.set_ylabel(label)
        ax.set_yscale("log")
        plain_log_axis(ax.yaxis)                  # 10⁻³ as text, not mathtext
        ax.grid(alpha=0.3, which="both")
        minor_log_grid(ax)                        # the minor grid as one collection, not a tick each
    ax_p.legend(loc="upper left", ncol=3, fontsize=8)


def plot_recording_overview(rec, detected: bool = False) -> Figure | None:
    """The streams a recording has, over time: one panel per stream, none for a missing one.

    Parameters
    ----------
    rec : Recording
        IMU norms (``|gyro|`` rad/s, ``|specific force|`` g) when it has ``imu``; observations
        per frame for ``markers`` (IR blobs per camera), ``markers3d`` (labelled markers per
        frame) or the sample interval (ms) of ``poses``.
    detected : bool
        The blobs were detected in the raw frames (OUT/markers.csv), not read from the recording.

    Returns
    -------
    Figure or None
        None when the recording has neither an IMU nor an optical stream.
    """
    panels = ([_imu_panel] if rec.imu is not None else []) + \
        ([_OPTICAL_PANELS[rec.optical_kind]] if rec.optical_kind in _OPTICAL_PANELS else [])
    if not panels:
        return None
    fig = Figure(figsize=(10, 0.6 + 2.2 * len(panels)))
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    fixed_margins(fig, left=0.72, right=0.12, top=0.3, bottom=0.48, hspace=0.32)   # no layout pass per draw
    for panel, ax in zip(panels, axes):
        panel(ax, rec, detected)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    return fig


def _imu_panel(ax, rec, detected) -> None:
    imu = rec.imu
    t = imu["t"].to_numpy()
    columns = _columns(ax)
    ax.plot(*envelope(t, np.linalg.norm(imu[["gx", "gy", "gz"]].to_numpy(), axis=1), columns), lw=0.6,
            label="|gyro| (rad/s)")
    ax.plot(*envelope(t, np.linalg.norm(imu[["ax", "ay", "az"]].to_numpy(), axis=1) / 9.81, columns), lw=0.6,
            label="|specific force| (g)")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("IMU (imu.csv)")


def _columns(ax) -> int:
    """Time columns of :func:`~mocap.plotting.envelope` for a curve across ``ax``'s figure."""
    return int(ax.figure.get_figwidth() * ENVELOPE_COLUMNS_PER_INCH)


def _step_mid(t: np.ndarray, y: np.ndarray) -> tuple:
    """The polyline ``ax.step(t, y, where="mid")`` draws: ``(x, y)`` of its corners."""
    mid = 0.5 * (t[1:] + t[:-1])
    x = np.concatenate([t[:1], np.repeat(mid, 2), t[-1:]])
    return x, np.repeat(y, 2)


def _blobs_panel(ax, rec, detected) -> None:
    for cam, group in rec.markers.groupby("camera", sort=True):
        counts = group.dropna(subset=["u"]).groupby("t").size()
        all_t = np.unique(group["t"].to_numpy())
        steps = _step_mid(all_t, counts.reindex(all_t, fill_value=0).to_numpy().astype(float))
        ax.plot(*envelope(*steps, _columns(ax)), lw=0.6, label=str(cam))   # the step curve, drawn as its corners
    ax.set_ylabel("blobs per frame")
    ax.legend(fontsize=8, loc="upper right", title="camera", title_fontsize=8)
    source = "detected in the raw frames → OUT/markers.csv" if detected else "markers.csv"
    ax.set_title(f"IR blobs per camera frame, 2-D ({source})")


def _markers3d_panel(ax, rec, detected) -> None:
    counts = rec.markers3d.dropna(subset=["x"]).groupby("t").size()
    steps = _step_mid(counts.index.to_numpy(dtype=float), counts.to_numpy().astype(float))
    ax.plot(*envelope(*steps, _columns(ax)), lw=0.6)
    ax.set_ylabel("markers per frame")
    ax.set_title("labelled 3-D markers seen per frame (markers3d.csv)")


def _poses_panel(ax, rec, detected) -> None:
    t = rec.poses["t"].to_numpy()
    ax.plot(*envelope(t[1:], np.diff(t) * 1e3, _columns(ax)), lw=0.6)
    ax.set_ylabel("pose interval (ms)")
    ax.set_title("optical poses: time between samples (poses.csv)")


_OPTICAL_PANELS = {"markers": _blobs_panel, "markers3d": _markers3d_panel, "poses": _poses_panel}
