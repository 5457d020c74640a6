"""Recorded ball flights: the ``ball.csv`` stream of a recording (:func:`mocap.io.read_ball`) as flights.

Table frame, SI units as in :mod:`playback.ball`. The ``points`` form gives ball centres directly;
the ``pixels`` form is triangulated (linear DLT over every camera that saw the ball at that time,
:func:`playback.ball.triangulate`) with the rig's cameras. Rows are split into flights by the
``flight`` column, or without one at gaps longer than ``gap`` seconds.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ._dragaware import DragAwarePredictor
from ._tracking import triangulate


def _points(frame: pd.DataFrame, cameras) -> pd.DataFrame:
    """``t, x, y, z[, flight]`` rows of a ball frame of either form (seen balls only)."""
    if frame.attrs.get("form", "points") == "points":
        out = frame
    else:
        keys = ["flight", "t"] if "flight" in frame else ["t"]
        names = [cam.name for cam in cameras]
        wide = frame.assign(camera=frame["camera"].astype(str)).pivot_table(
            index=keys, columns="camera", values=["u", "v"], aggfunc="first", observed=True)
        uv = np.stack([np.stack([wide[("u", n)].to_numpy() if ("u", n) in wide else np.full(len(wide), np.nan),
                                 wide[("v", n)].to_numpy() if ("v", n) in wide else np.full(len(wide), np.nan)],
                                axis=1) for n in names])                    # (C, n, 2)
        seen = np.isfinite(uv).all(axis=2)
        p = np.full((len(wide), 3), np.nan)
        for mask in {tuple(col) for col in seen.T if col.sum() >= 2}:      # rows seen by the same cameras
            cams = np.flatnonzero(mask)
            rows = (seen.T == np.array(mask)).all(axis=1)
            p[rows] = triangulate([cameras[c] for c in cams], uv[cams][:, rows])
        out = wide.index.to_frame(index=False).assign(x=p[:, 0], y=p[:, 1], z=p[:, 2])
    return out[np.isfinite(out[["x", "y", "z"]].to_numpy()).all(axis=1)]


def recorded_flights(frame: pd.DataFrame, cameras=(), gap: float = 0.1) -> list:
    """Flights of a ball stream.

    Parameters
    ----------
    frame : DataFrame
        From :func:`mocap.io.read_ball` (``attrs["form"]`` ``points`` or ``pixels``).
    cameras : sequence of Camera
        The rig's cameras (the ``pixels`` form only).
    gap : float
        Without a ``flight`` column, a gap (s) longer than this starts a new flight.

    Returns
    -------
    list of (int, ndarray (K,), ndarray (K, 3))
        Flight id, times (s) and ball centres (m, table frame), in recording order.
    """
    pts = _points(frame, list(cameras))
    t = pts["t"].to_numpy(dtype=float)
    p = pts[["x", "y", "z"]].to_numpy(dtype=float)
    if "flight" in pts:
        ids = pts["flight"].to_numpy()
    else:
        ids = np.concatenate([[0], np.cumsum(np.diff(t) > gap)]) if len(t) else np.zeros(0, dtype=int)
    order = np.unique(ids, return_index=True)[1]
    return [(int(ids[i]), t[ids == ids[i]], p[ids == ids[i]]) for i in sorted(order)]


PREDICTION_COLUMNS = ["flight", "t_made", "phase", "t_hit", "x_hit", "y_hit", "z_hit", "sd_y", "sd_z", "t_sd",
                      "t_obs", "y_obs", "z_obs", "lead_ms", "err_mm"]
"""Columns of predictions.csv: times (s), positions (m, table frame), lead (ms before the observed
crossing), error (mm, at the plane); the observed columns are empty where the flight does not show
its crossing."""


def predict_recorded(frame: pd.DataFrame, cameras, hit_x: float, every: float = 0.02,
                     hit_before: float | None = None) -> pd.DataFrame:
    """Predictions every ``every`` s on each recorded flight, learning flight by flight in recording order.

    A :class:`~playback.ball.DragAwarePredictor` predicts from the observations up to each decision time
    (until the observed crossing, or the flight's end), then learns from the whole flight
    (``partial_fit``). The hitting plane is ``x = hit_x`` (m), or with ``hit_before`` (s) each flight's
    own: where its ball is ``hit_before`` s before its last observation (the receiver's hit; issue 15
    measured its real flights with 0.04). Returns a frame of :data:`PREDICTION_COLUMNS`.
    """
    pred = DragAwarePredictor(hit_x=hit_x)
    rows = []
    for fid, t, p in recorded_flights(frame, cameras):
        if len(t) < 3:
            continue
        if hit_before is not None:
            pred.hit_x = float(np.interp(t[-1] - hit_before, t, p[:, 0]))
        obs = pred.observed_crossing(t, p)
        end = t[-1] if obs is None else min(obs[0], t[-1])
        for tn in np.arange(t[0] + every, end, every):
            m = t <= tn
            hp = pred.predict(t[m], p[m], float(tn))
            if hp is None:
                continue
            seen = [np.nan] * 5 if obs is None else [
                obs[0], obs[1], obs[2], (obs[0] - tn) * 1000, float(np.hypot(hp.p_hit[1] - obs[1], hp.p_hit[2] - obs[2])) * 1000]
            rows.append([fid, tn, hp.phase, hp.t_hit, *hp.p_hit, np.sqrt(hp.cov[1, 1]), np.sqrt(hp.cov[2, 2]),
                         hp.t_sd, *seen])
        pred.partial_fit(t, p)
    return pd.DataFrame(rows, columns=PREDICTION_COLUMNS)

