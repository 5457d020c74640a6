"""Figures of the mocap stage: recording overview and the fusion comparison (paper Fig. 5).

Every function returns a matplotlib Figure (Agg backend; nothing is shown or saved here).
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from . import quaternion as quat


_STYLE = {"optical": dict(color="tab:orange", lw=0.8, alpha=0.8),
          "inertial": dict(color="tab:green", lw=0.8, alpha=0.8),
          "fused": dict(color="tab:blue", lw=1.2),
          "truth": dict(color="black", lw=0.8, ls="--")}


def plot_fusion(trajectories: dict, window: tuple | None = None) -> Figure:
    """Position per axis over time for several estimates of the same paddle motion.

    Parameters
    ----------
    trajectories : dict of str → Trajectory
        E.g. ``{"optical": ..., "inertial": ..., "fused": ..., "truth": ...}``; any subset.
        Positions are the paddle origin in the world frame (m).
    window : (float, float), optional
        Time window (s) to show; default: the first 4 s of motion of the fused (or first) trajectory.

    Returns
    -------
    Figure
        Three rows (x, y, z position in mm) and a fourth row with the orientation error against
        truth (deg) where truth is given.
    """
    trajectories = {k: v for k, v in trajectories.items() if v is not None and len(v)}
    ref = trajectories.get("fused") or next(iter(trajectories.values()))
    if window is None:
        moving = np.flatnonzero(ref.speed > 0.5)
        start = ref.t[moving[0]] - 0.5 if len(moving) else ref.t[0]
        window = (max(start, ref.t[0]), max(start, ref.t[0]) + 4.0)
    has_truth = "truth" in trajectories
    rows = 4 if has_truth else 3
    fig = Figure(figsize=(10, 2.2 * rows), constrained_layout=True)
    axes = fig.subplots(rows, 1, sharex=True)
    for name, tr in trajectories.items():
        part = tr.between(*window)
        style = _STYLE.get(name, {})
        for k, ax in enumerate(axes[:3]):
            ax.plot(part.t, part.p[:, k] * 1e3, label=name, **style)
    for k, ax in enumerate(axes[:3]):
        ax.set_ylabel(f"{'xyz'[k]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", ncol=len(trajectories), fontsize=8)
    axes[0].set_title("Paddle position, world frame: optical vs inertial vs fused")
    if has_truth:
        truth = trajectories["truth"]
        for name, tr in trajectories.items():
            if name == "truth":
                continue
            part = tr.between(*window)
            err = np.rad2deg(quat.angle_between(part.q, truth.interpolate(part.t).q))
            axes[3].plot(part.t, err, label=name, **_STYLE.get(name, {}))
        axes[3].set_ylabel("orientation error (deg)")
        axes[3].set_yscale("log")
        axes[3].grid(alpha=0.3)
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
