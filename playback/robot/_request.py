"""A user's request for a stroke on the arm (a pattern, a hitting point, a hitting time), mapped through
the embodiment and judged: :func:`embodied_stroke`, :func:`replay_embodied` and :func:`verdict`
(private to :mod:`playback.robot`).

A request that cannot be met is refused with an :class:`~mocap.base.InputError` (the CLI's one line
and exit code 2) unless ``extrapolate`` is set: a hitting point outside the demonstrated range
(widened by 10 %), or a hitting time earlier than the arm can make within its joint limits.
"""
from __future__ import annotations

import warnings

import numpy as np

from mocap.base import InputError
from patterns.export import select_pattern
from patterns.generalize import ExtrapolationWarning

from ._arm import Arm
from ._embodiment import EmbodimentMap, MappedStroke
from ._replay import Replay, replay

MAX_TIME_SCALE = 2.0
"""A stroke slowed more than this is no longer the demonstrated one: the verdict says so."""
TIME_TOLERANCE = 0.005
"""Hitting later than asked by more than this (s) is a time the arm cannot make."""


def embodied_stroke(patternset, pattern: int | None = None, hit=None, at: float | None = None,
                    arm: Arm | None = None, embodiment: EmbodimentMap | None = None, rate_hz: float = 200.0,
                    extrapolate: bool = False) -> MappedStroke:
    """The requested stroke mapped onto the arm and retimed (:meth:`EmbodimentMap.map`).

    ``hit`` (3,) m is where the *robot* should hit (table frame); it is taken back to the human's
    side (:meth:`EmbodimentMap.to_human`) to select or synthesise the pattern
    (:func:`patterns.export.select_pattern`). ``at`` (s) is the requested stroke-relative hitting
    time.
    """
    arm = arm if arm is not None else Arm()
    emb = embodiment or EmbodimentMap.for_patterns(patternset, arm)
    human_hit = None if hit is None else emb.to_human(np.asarray(hit, float).reshape(-1))
    with warnings.catch_warnings():
        if not extrapolate:
            warnings.simplefilter("error", ExtrapolationWarning)
        try:
            chosen = select_pattern(patternset, pattern, human_hit, at)
        except ExtrapolationWarning as exc:
            raise InputError(f"{exc} (robot hitting point {_fmt(hit)} m); pass --extrapolate to try it",
                             field="hit") from None
    mapped = emb.map(chosen, rate_hz)
    r = mapped.report
    if at is not None and r["hit_time"] > at + TIME_TOLERANCE:
        r["reasons"].append(f"time: the arm hits {r['hit_time']:.3f} s after the start, {at:.3f} s asked")
        if not extrapolate:
            raise InputError(f"the arm needs {r['hit_time']:.3f} s from the stroke start to the hit within its joint "
                             f"velocity and acceleration limits, {at:.3f} s asked; pass --extrapolate to "
                             "play it late", field="at")
    return mapped


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in np.asarray(v, float)) + ")"


def verdict(report: dict, metrics: dict) -> tuple[bool, list]:
    """``(feasible, reasons)`` of a mapped stroke's report and its replay's metrics."""
    reasons = list(report.get("reasons", []))
    if metrics.get("clipped_samples", 0):
        reasons.append(f"unreachable: {metrics['clipped_samples']} samples clipped to the workspace")
    if metrics.get("joint_limit_violations", 0):
        reasons.append(f"limits: {metrics['joint_limit_violations']} joint-limit violations")
    if metrics.get("body_contacts", 0):
        reasons.append(f"contact: {metrics['body_contacts']} samples with the arm touching the body")
    scale = metrics.get("time_scale", 1.0) * report.get("time_scale", 1.0)
    if scale > MAX_TIME_SCALE:
        reasons.append(f"time scale: the stroke is slowed {scale:.2f}x (more than {MAX_TIME_SCALE:g}x)")
    return not reasons, reasons


def replay_embodied(mapped: MappedStroke, arm: Arm | None = None, weighting: str = "full",
                    rate_hz: float = 200.0, progress=None) -> Replay:
    """Replay a retimed mapped stroke at its own timing (no further time scaling: the joint
    velocity limits are already respected by the retiming; the IK's saturation handles the rest),
    with the embodiment report, ``feasible`` and ``reasons`` on the result."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # clipping warnings: the verdict reports them
        rep = replay(mapped.trajectory, arm, weighting=weighting, rate_hz=rate_hz, progress=progress,
                     max_time_scale=1.0)
    rep.embodiment = dict(mapped.report)
    rep.feasible, rep.reasons = verdict(mapped.report, rep.metrics)
    return rep
