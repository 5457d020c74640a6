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
