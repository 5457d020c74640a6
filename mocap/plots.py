"""Figures of the mocap stage: recording overview and the fusion comparison (paper Fig. 5).

Every function returns a matplotlib Figure (Agg backend; nothing is shown or saved here).
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .base import rotations as quat


_STYLE = {"optical": dict(color="tab:orange", lw=0.8, alpha=0.8),
          "inertial": dict(color="tab:green", lw=0.8, alpha=0.8),
          "fused": dict(color="tab:blue", lw=1.2),
          "truth": dict(color="black", lw=0.8, ls="--")}


def plot_fusion(trajectories: dict, window: tuple | None = None) -> Figure:
    """Position per axis over one stroke for several estimates of the same paddle motion.

    Parameters
    ----------
    trajectories : dict of str → Trajectory
        E.g. ``{"optical": ..., "inertial": ..., "fused": ..., "truth": ...}``; any subset.
        Positions are the paddle origin in the world frame (m).
    window : (float, float), optional
        Time window (s); default: 2.5 s from just before the first motion of the fused
        (or first) trajectory — about one stroke, as in the paper's Fig. 5.

    Returns
    -------
    Figure
        Three rows of x, y, z position (mm; the axis limits follow the fused estimate, so a
        drifting inertial curve leaves the plot rather than flattening it) and, where truth is
        given, rows of position error (mm) and orientation error (deg) against truth, log scale.
    """
    trajectories = {k: v for k, v in trajectories.items() if v is not None and len(v)}
    ref = trajectories.get("fused") or next(iter(trajectories.values()))
    if window is None:
        moving = np.flatnonzero(ref.speed > 0.3)
        start = max(ref.t[moving[0]] - 0.3, ref.t[0]) if len(moving) else ref.t[0]
        window = (start, start + 2.5)
    truth = trajectories.get("truth")
    rows = 5 if truth is not None else 3
    fig = Figure(figsize=(10, 1.9 * rows + 0.6), constrained_layout=True)
    axes = fig.subplots(rows, 1, sharex=True)
    parts = {name: tr.between(*window) for name, tr in trajectories.items()}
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
    axes[0].set_title("Paddle position, world frame: optical vs inertial vs fused")
    if truth is not None:
        for name, part in parts.items():
            if name == "truth" or not len(part):
                continue
            ref_part = truth.interpolate(part.t)
            style = _STYLE.get(name, {})
            axes[3].plot(part.t, np.linalg.norm(part.p - ref_part.p, axis=1) * 1e3, label=name, **style)
            axes[4].plot(part.t, np.rad2deg(quat.angle_between(part.q, ref_part.q)), label=name, **style)
        for ax, label in ((axes[3], "position error (mm)"), (axes[4], "orientation error (deg)")):
            ax.set_ylabel(label)
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
        axes[3].legend(loc="upper left", ncol=3, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    return fig


def plot_recording_overview(rec) -> Figure:
    """Streams of a recording over time: IMU norms and optical observations per frame."""
    fig = Figure(figsize=(10, 4.5), constrained_layout=True)
    axes = fig.subplots(2, 1, sharex=True)
    imu = rec.imu
    if imu is not None:
        t = imu["t"].to_numpy()
        axes[0].plot(t, np.linalg.norm(imu[["gx", "gy", "gz"]].to_numpy(), axis=1), lw=0.6, label="|gyro| (rad/s)")
        axes[0].plot(t, np.linalg.norm(imu[["ax", "ay", "az"]].to_numpy(), axis=1) / 9.81, lw=0.6,
                     label="|specific force| (g)")
        axes[0].legend(fontsize=8, loc="upper right")
    axes[0].set_title("IMU")
    axes[0].grid(alpha=0.3)
    kind = rec.optical_kind
    if kind == "markers":
        m = rec.markers
        for cam, group in m.groupby("camera", sort=True):
            counts = group.dropna(subset=["u"]).groupby("t").size()
            all_t = np.unique(group["t"].to_numpy())
            axes[1].step(all_t, counts.reindex(all_t, fill_value=0).to_numpy(), where="mid", lw=0.6, label=str(cam))
        axes[1].set_ylabel("blobs per frame")
        axes[1].legend(fontsize=8, loc="upper right")
    elif kind == "markers3d":
        m = rec.markers3d.dropna(subset=["x"])
        counts = m.groupby("t").size()
        axes[1].step(counts.index, counts.to_numpy(), where="mid", lw=0.6)
        axes[1].set_ylabel("markers per frame")
    elif kind == "poses":
        t = rec.poses["t"].to_numpy()
        axes[1].plot(t[1:], np.diff(t) * 1e3, lw=0.6)
        axes[1].set_ylabel("pose interval (ms)")
    axes[1].set_title(f"optical stream: {kind or 'none'}")
    axes[1].grid(alpha=0.3)
    axes[1].set_xlabel("time (s)")
    return fig
