"""Figures of playback: a replay's tracking errors (with limit margin and body distance) and stills (Fig. 10),
a rally, and the hitting-plane predictions on recorded ball flights."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from mocap.plotting import fixed_margins

from .robot import Arm, render_stills, still_indices


def plot_tracking(replay, other=None, labels=("weighted", "W = I"), arm=None):
    """Paddle tracking error, joint-limit margin and arm–body distance over time.

    Every line is in a legend: the replay(s), the tracking targets (RMSE ≤ 2 mm, ≤ 1°) and the
    zero lines of the margin (a joint at its limit) and of the distance (contact with the body).

    Parameters
    ----------
    replay : playback.robot.Replay
    other : Replay, optional
        A second replay of the same desired trajectory (e.g. W = I) drawn dashed.
    arm : playback.robot.Arm, optional
        For the joint limits; default limits from the URDF in ``replay.info``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    arm = arm if arm is not None else Arm(replay.info["urdf"], replay.info["base_position"],
                                          replay.info["base_orientation"])
    fig = Figure(figsize=(7, 8))
    ax = fig.subplots(4, 1, sharex=True)
    for rep, style, label in ((replay, "-", labels[0]), (other, "--", labels[1])):
        if rep is None:
            continue
        ax[0].plot(rep.t, rep.pos_err * 1000, style, label=label)     # the replays' legend: panel 0 only
        ax[1].plot(rep.t, np.degrees(rep.rot_err), style)
        ax[2].plot(rep.t, np.min(arm.limit_margin(rep.q), axis=1), style)
        ax[3].plot(rep.t, rep.body_dist * 100, style)
    ax[0].axhline(2.0, color="grey", lw=0.8, ls=":", label="target: RMSE ≤ 2 mm")
    ax[1].axhline(1.0, color="grey", lw=0.8, ls=":", label="target: RMSE ≤ 1°")
    ax[2].axhline(0.0, color="red", lw=0.8, ls=":", label="0: a joint at its limit")
    ax[3].axhline(0.0, color="red", lw=0.8, ls=":", label="0: arm touches the body")
    ax[0].set_ylabel("position error (mm)")
    ax[1].set_ylabel("rotation error (°)")
    ax[2].set_ylabel("min joint-limit\nmargin (rad)")
    ax[3].set_ylabel("arm–body\ndistance (cm)")
    ax[3].set_xlabel(f"time (s), time scale {replay.time_scale:.2f}")
    for a in ax:
        a.legend(loc="best", fontsize=7, framealpha=0.9)
    m = replay.metrics
    if m:
        ax[0].set_title(f"RMSE {m['pos_rmse_m'] * 1000:.2f} mm, {m['rot_rmse_deg']:.2f}°; "
                        f"limit violations {m['joint_limit_violations']}, body contacts {m['body_contacts']}",
                        fontsize=9)
    fixed_margins(fig, left=0.85, right=0.12, top=0.3, bottom=0.5, hspace=0.12)    # no layout pass
    return fig


def plot_stills(images, times=None, title="Stills from the replayed stroke", n: int = 4):
    """A row of rendered stills (paper Fig. 10).

    Parameters
    ----------
    images : list of ndarray (H, W, 3) uint8, or a Replay
        Stills, or a replay to render ``n`` stills of (pybullet TinyRenderer).
    times : array_like, optional
        Time (s) of each still, shown above it (taken from the replay when one is given).
    """
    if hasattr(images, "q") and hasattr(images, "t"):
        rep = images
        times = rep.t[still_indices(rep, n)]
        images = render_stills(rep, n)
    n = len(images)
    fig = Figure(figsize=(3.2 * n, 2.8))
    ax = np.atleast_1d(fig.subplots(1, n))
    for i, (a, img) in enumerate(zip(ax, images)):
        a.imshow(img)
        a.set_axis_off()
        if times is not None:
            a.set_title(f"t = {times[i]:.2f} s", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fixed_margins(fig, left=0.05, right=0.05, top=0.55, bottom=0.05, wspace=0.1)    # no layout pass
    return fig


def plot_rally(result):
    """Figure of a :class:`playback.rally.RallyResult`: landing points on the opponent's court with the target and its 30 cm circle, and the
    hitting-point prediction error at the last re-plan. Returns a matplotlib Figure (Agg)."""
    from .ball import NET_X, TABLE_LENGTH, TABLE_WIDTH   # here: a replay's figures need no ball model

    t = result.table
    fig = Figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    ax.add_patch(Rectangle((0, -TABLE_WIDTH / 2), TABLE_LENGTH, TABLE_WIDTH,
                                              fill=False, color="0.3"))
    ax.plot([NET_X, NET_X], [-TABLE_WIDTH / 2 - 0.15, TABLE_WIDTH / 2 + 0.15], color="k", lw=2)
    tx, ty = result.config.target
    ax.add_patch(Circle((tx, ty), 0.30, fill=False, ls="--", color="tab:green"))
    ax.plot(tx, ty, "x", color="tab:green", ms=10, label="target (30 cm circle)")
    ok = t["returned"] == 1
    ax.plot(t.loc[ok, "land_x"], t.loc[ok, "land_y"], "o", ms=4, color="tab:blue", label="returned")
    bad = (t["returned"] == 0) & np.isfinite(t["land_x"])
    ax.plot(t.loc[bad, "land_x"], t.loc[bad, "land_y"], "o", ms=4, color="tab:red", label="landed off court")
    s = result.summary()
    ax.set_title(f"{s['balls']} balls: hit {100 * s['hit_rate']:.0f} %, returned {100 * s['returned_rate']:.0f} %, "
                 f"≤ 30 cm {100 * s['within_30cm_rate']:.0f} %", fontsize=10)
    ax.set_xlim(-0.6, TABLE_LENGTH + 0.6)
    ax.set_ylim(-1.1, 1.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, table frame)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8, loc="lower left")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(1000 * t["pred_err_m"], 1000 * t["pred_err_s"], ".", color="tab:purple")
    ax2.axvline(10, color="0.5", ls=":")
    ax2.axhline(10, color="0.5", ls=":")
    ax2.axhline(-10, color="0.5", ls=":")
    ax2.set_xlabel("hitting-point error at the last re-plan (mm)")
    ax2.set_ylabel("hitting-time error (ms)")
    ax2.set_title("prediction at the last re-plan (target ≤ 10 mm, ≤ 10 ms)", fontsize=10)
    fig.tight_layout()
    return fig


def plot_predictions(table):
    """Figure of predictions on recorded flights (a :data:`playback.ball.PREDICTION_COLUMNS` frame):
    the error (mm) at the hitting plane against the lead time (ms) before the observed crossing, or the
    predicted heights against time where no crossing was observed. Returns a matplotlib Figure (Agg)."""
    fig = Figure(figsize=(6.5, 4))
    ax = fig.add_subplot(1, 1, 1)
    scored = table.dropna(subset=["err_mm"])
    if len(scored):
        sc = ax.scatter(scored["lead_ms"], scored["err_mm"], c=scored["flight"], s=8, cmap="viridis")
        ax.set_xlabel("time before the observed crossing (ms)")
        ax.set_ylabel("error at the hitting plane (mm)")
        ax.invert_xaxis()
        fig.colorbar(sc, ax=ax, label="flight")
    else:
        ax.scatter(table["t_made"], table["z_hit"], s=8)
        ax.set_xlabel("prediction time (s)")
        ax.set_ylabel("predicted height at the plane (m)")
    ax.set_title(f"{table['flight'].nunique()} flights, {len(table)} predictions")
    fig.tight_layout()
    return fig
