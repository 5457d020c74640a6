"""fusion.json's ``warnings``: every estimate not identified, correction applied or check failed.

Each entry is ``{"code", "message", "value"}``; the codes are stable identifiers (a fault group
first: ``time_offset_applied``, ``clock_drift_applied``, ``imu_mount_rotation_corrected``,
``lever_arm_corrected``, ``camera_bias``, ...), the message one line for a human, the value the
figure it is about (SI units, or a list). The stage only records them; the app layer prints them
(``strokelab fuse`` on stderr, the report at its top).
"""
from __future__ import annotations


def warn(info: dict, code: str, message: str, value=None) -> None:
    """Append a warning to ``info["warnings"]`` (created if missing)."""
    info.setdefault("warnings", []).append({"code": code, "message": " ".join(message.split()), "value": value})


OPTICAL_GAP_WARN_S = 5.0
"""Longest optical gap (s) that fuse leaves unsaid: the real BROAD-09 trial's occlusions last up to
2.1 s, which the smoother bridges; an IMU dead-reckoned alone for longer drifts by metres."""


def warn_optical_gaps(info: dict, limit: float = OPTICAL_GAP_WARN_S) -> None:
    """Warn (``optical_gap``, value the longest gap's duration, s) when the fused trajectory has an
    optical gap longer than ``limit`` s.

    Parameters
    ----------
    info : dict
        fusion.json's content: ``optical_gaps`` (list of ``{"t_start", "t_end", "duration_s"}``, s)
        and ``duration_s`` (the recording's, s); an IMU-only or optical-only run has no gaps.
    limit : float
        Longest gap (s) left unsaid.
    """
    gaps = [g for g in info.get("optical_gaps") or [] if g["duration_s"] > limit]
    if not gaps:
        return
    worst = max(gaps, key=lambda g: g["duration_s"])
    share = f"; {100 * worst['duration_s'] / info['duration_s']:.0f} % of the recording" if info.get("duration_s") else ""
    more = f" and {len(gaps) - 1} more over {limit:g} s" if len(gaps) > 1 else ""
    warn(info, "optical_gap",
         f"no optical update for {worst['duration_s']:.1f} s (t = {worst['t_start']:.1f} … {worst['t_end']:.1f} s"
         f"{share}){more}: the trajectory there is the IMU's dead reckoning, whose position drifts by metres "
         "within seconds; was the optical stream cut short, or the markers occluded?", worst["duration_s"])
