"""Plain-language readings of the fusion's diagnostics for the report's Fusion section (fusion.json's NIS)."""
from __future__ import annotations

NIS_CONSISTENT = (0.8, 1.25)
"""NIS per degree of freedom inside which the report calls the filter's noise model right."""


def nis_verdict(nis: float) -> tuple:
    """``(short verdict, explanation)`` of a NIS per degree of freedom."""
    lo, hi = NIS_CONSISTENT
    if nis < lo:
        return ("pessimistic (NIS < 1): stated noise larger than the real one",
                "Below 1: the optical measurements agree with the filter's predictions better than its noise "
                "model expects, i.e. the stated IMU and optical noise are pessimistic (the sensors are less noisy "
                "than configured). The trajectory is still usable; the uncertainty the filter states is too large, "
                "and its weighting of IMU against optics is not the optimal one.")
    if nis > hi:
        return ("optimistic (NIS > 1): stated noise smaller than the real one",
                "Above 1: the innovations are larger than the noise model allows, i.e. the stated noise is "
                "optimistic, or the data has outliers, a miscalibrated rig or a time offset between the streams; "
                "the fused trajectory may be worse, and more confident, than it should be.")
    return ("right (NIS ≈ 1)", "Close to 1: the noise model matches the data.")


def consistency_note(info: dict) -> str | None:
    """A plain-language reading of the filter's NIS for the Fusion section (None without innovations)."""
    inn = info.get("innovations") or {}
    nis = inn.get("nis_per_dof")
    if nis is None:
        return None
    within = inn.get("nis_within_95")
    share = f"; {100 * within:.0f} % of the updates fall inside the 95 % χ² interval (≈ 95 % when right)" \
        if within is not None else ""
    return (f"Filter consistency: NIS per degree of freedom {nis:.2f}{share}. The NIS (normalised innovation "
            "squared) weighs each optical measurement's difference from the filter's prediction by the "
            "uncertainty the filter expected from its noise model; averaged per measured degree of freedom it is "
            "≈ 1 when the stated noise is right. " + nis_verdict(nis)[1])
