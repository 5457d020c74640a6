"""The outcome of a rally: one row per ball (rally.csv), the summary against the targets
(rally.json) and the figure (rally.png)."""
from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from mocap.base import write_bytes, write_csv, write_text

from ..ball import NET_X, TABLE_LENGTH, TABLE_WIDTH, PaddleModel

RALLY_COLUMNS = ["ball", "hit", "returned", "land_x", "land_y", "target_x", "target_y", "pred_err_m", "pred_err_s",
                 "reason"]
"""Columns of rally.csv, in order. ``reason`` is empty for a ball hit and returned, else one of
``serve short``, ``late`` (no prediction in time), ``unreachable``, ``contact missed`` (not hit),
``net``, ``long``, ``wide`` (hit, not on the opponent's court)."""


def miss_reason(land_x: float, land_y: float) -> str:
    """Why a returned ball is not on the opponent's court: ``net`` (no landing past the net),
    ``long`` (past the end line) or ``wide`` (past a side line); landing point in m, table frame
    (a landing on the court that is no return touched the net: ``net``)."""
    if not np.isfinite(land_x) or land_x <= NET_X:
        return "net"
    if land_x > TABLE_LENGTH:
        return "long"
    return "wide" if abs(land_y) > TABLE_WIDTH / 2 else "net"      # on the court after touching the net


@dataclass
class RallyResult:
    """All balls of a rally.

    Attributes
    ----------
    table : DataFrame
        One row per ball, :data:`RALLY_COLUMNS`.
    balls : list of BallResult
    wall_time : float
        Compute time (s, wall clock).
    config : RallyConfig
    serve_distribution : str
    paddle_model : PaddleModel
    cpu_time : float
        Compute time (s, CPU time of this process: fairer than the wall clock on a shared machine).
    """

    table: pd.DataFrame
    balls: list
    wall_time: float
    config: "RallyConfig"
    serve_distribution: str
    paddle_model: PaddleModel
    cpu_time: float | None = None

    @property
    def simulated_time(self) -> float:
        """Ball time simulated (s), summed over the balls: from the serve to the return's landing (or
        to the end of the contact window when there is no return)."""
        return float(sum(b.detail.get("t_end", b.detail.get("t_hit_true", 0.0)) for b in self.balls))

    def summary(self) -> dict:
        """Rates and errors against the issue's targets."""
        t = self.table
        n = len(t)
        land = t[["land_x", "land_y"]].to_numpy(float)
        dist = np.linalg.norm(land - t[["target_x", "target_y"]].to_numpy(float), axis=1)
        within = np.where(t["returned"].to_numpy() == 1, dist <= 0.30, False)
        return {
            "balls": n,
            "hit_rate": float(t["hit"].mean()),
            "returned_rate": float(t["returned"].mean()),
            "within_30cm_rate": float(np.mean(within)),
            "landing_error_median_m": float(np.nanmedian(np.where(t["returned"] == 1, dist, np.nan)))
            if (t["returned"] == 1).any() else None,
            "pred_err_m_median": float(np.nanmedian(t["pred_err_m"])),
            "pred_err_m_max": float(np.nanmax(t["pred_err_m"])),
            "pred_err_s_abs_median": float(np.nanmedian(np.abs(t["pred_err_s"]))),
            "pred_err_s_abs_max": float(np.nanmax(np.abs(t["pred_err_s"]))),
            "wall_time_s": self.wall_time,
            "real_time_factor": self.simulated_time / self.wall_time if self.wall_time > 0 else None,
            "cpu_time_s": self.cpu_time,
            "real_time_factor_cpu": self.simulated_time / self.cpu_time if self.cpu_time else None,
            "serve_distribution": self.serve_distribution,
            "target": list(self.config.target),
            "paddle_model": dict(zip(("restitution", "friction"), self.paddle_model.coefficients)),
        }

    def save(self, out_dir) -> list:
        """Write ``rally.csv``, ``rally.json`` (summary) and ``rally.png`` (figure) into ``out_dir`` (atomically)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        files = [write_csv(out / "rally.csv", self.table, float_format="%.6g")]
        summary = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in self.summary().items()}
        files.append(write_text(out / "rally.json", json.dumps(summary, indent=2) + "\n"))
        from ..plots import plot_rally      # matplotlib only when a figure is written

        fig = plot_rally(self)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        files.append(write_bytes(out / "rally.png", buf.getvalue()))
        return files
