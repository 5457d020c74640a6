"""The IMU clock on the optical clock: the time-offset estimates of :func:`mocap.fusion.fuse` in order.

1. :func:`coarse_times`: offset within ±0.5 s and drift from the gyro against the optical rotation
   angles (:func:`mocap.fusion.estimate_time_offset`) or, when rotation does not identify it, from
   the accelerometer (:mod:`._accel_offset`);
2. :func:`refined_times`: the fine offset (and drift) from the full rotation vectors, the mount known;
3. :func:`innovation_times`: on short sessions (on long ones after an applied drift, or before a
   mount correction a clock error could explain), the offset and drift from the filter's own
   innovations (:func:`mocap.fusion._innovation_timing.innovation_timing`), which pin them to a
   few hundredths of a millisecond and a few ppm where the rotation pins them only to tenths of a
   millisecond and tens of ppm. When that moves the times, :func:`mocap.fusion.fuse` prepares the
   filter again (start state, noise calibration, mount) and runs it again, while a pass moves the
   times (at most ``mocap.fusion._fuse.TIMING_PASSES``): each pass's filter was fitted on the times
   before it, which biases its optimum (fast-forehand, 6 strokes, +50 ppm: 0.17 ms, 2.3x the nominal orientation
   error, the second pass finds the rest; tall seed 4, +200 ppm: the second pass leaves 0.15 ms,
   1.57x, the third finds it and the fourth moves nothing);
4. :func:`timing_warnings`: what was applied or not identified, as fusion.json warnings.

True time = IMU stamp + offset; all corrections are linear in time.
"""
from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from ._accel_offset import accel_timing
from ._innovation_timing import innovation_timing
from ._time_offset import corrected_times, estimate_time_offset, refine_time_offset
from ._warnings import warn


def coarse_times(t, gyro, accel, obs, gravity, info):
    """IMU times on the optical clock: shifted by the estimated offset (and drift) when clearly
    identified, from the gyro or, when rotation does not identify it, from the accelerometer."""
    timing = estimate_time_offset(t, gyro, obs)
    # applied only when clearly identified (it must explain the optical rotations much better)
    timing["applied"] = bool(timing["identified"] and timing["offset_s"] != 0.0 and timing["pairs"] >= 100
                             and timing["rms_rad"] < 0.7 * timing["rms_rad_at_zero"])
    timing["drift_applied"] = _drift_identified(timing)
    if not timing["identified"]:
        timing = accel_timing(t, accel, obs, gravity, timing)
    info["imu_time_offset"] = timing
    if timing["applied"] or timing["drift_applied"]:
        return corrected_times(t, timing)
    return t


INNOVATIONS_MAX_SESSION_S = 60.0    # longer sessions (s of filtering): :func:`innovation_times` after a drift only


def refined_times(t, t_stamp, gyro, obs, rig, timing, min_offset=3e-4, min_drift=10.0, significance=4.0,
                   drift_significance=3.0, long_drift_level=0.01):
    """IMU times after the fine time-offset estimate (full rotation vectors, mount known).

    An applied coarse offset is refined (with the drift when that was applied). Otherwise the fine
    estimate, offset and drift together, is applied on its own when it is significant: an offset of
    at least ``min_offset`` s and ``significance`` sigmas, or a drift of at least ``min_drift`` ppm
    and a p-value of a normal ``drift_significance`` sigmas (F(1, n − 1) against its jackknife
    variance, n the blocks' effective number for the drift: its information sits in the fast
    strokes, most of it in the blocks at the session's ends, so on a 6-stroke session n is 3-5 of
    10 blocks and a 3.5-sigma drift is p 0.04: left-forehand seed 0, fault-free, −271 ± 78 ppm; a
    small offset or drift the coarse search cannot separate from zero, e.g. 50 ppm over 40 s, yet
    enough to cost millimetres in fast strokes). On sessions longer than
    ``INNOVATIONS_MAX_SESSION_S`` (IMU span) the innovation timing follows only a drift applied
    here or before, or screened (:func:`innovation_times`), to pin it to a few ppm or undo it: a
    drift left unapplied is missed unless it is screened there, so the fine drift's level there is
    ``long_drift_level`` (left-forehand, 20 strokes, 63 s, +50 ppm: −65 ± 17 ppm on 10 effective
    blocks, p 0.004; missed, 18x nominal, at the short sessions' level), and a drift not applied
    (with an applied coarse offset: fitted on the refined times for it) leaves its p-value,
    ``timing["drift_screen_p"]``, for the innovation timing's screen."""
    if timing.get("method") == "accelerometer":      # rotation does not identify a finer offset
        return t
    long = t[-1] - t[0] > INNOVATIONS_MAX_SESSION_S
    if t is not t_stamp:        # a coarse offset was applied
        fine = refine_time_offset(t, gyro, obs, rig.paddle.imu_quaternion, drift=timing["drift_applied"])
        timing["refinement"] = fine
        timing["offset_s"] += fine["correction_s"]
        if timing["drift_applied"]:
            timing["drift_ppm"] += fine["drift_correction_ppm"]
        t = t + fine["correction_s"] + 1e-6 * fine["drift_correction_ppm"] * (t - fine["t_ref_s"])
        if long and not timing["drift_applied"]:        # the drift not tested finely yet: screened
            timing["drift_screen_p"] = refine_time_offset(t, gyro, obs, rig.paddle.imu_quaternion,
                                                          drift=True).get("drift_p_value", 1.0)
        return t
    if not timing["identified"]:
        return t
    fine = refine_time_offset(t, gyro, obs, rig.paddle.imu_quaternion, drift=True)
    timing["refinement"] = fine
    if fine["sigma_s"] is None:
        return t
    offset = abs(fine["correction_s"]) >= max(min_offset, significance * fine["sigma_s"])
    drift = (abs(fine["drift_correction_ppm"]) >= max(min_drift, drift_significance * fine["drift_sigma_ppm"])
             and fine["drift_p_value"] <= (long_drift_level if long else 2 * ndtr(-drift_significance)))
    if long and not drift:
        timing["drift_screen_p"] = fine["drift_p_value"]
    if not (offset or drift):
        return t
    k = fine["drift_correction_ppm"] if drift else 0.0
    timing.update(applied=True, offset_s=fine["correction_s"], offset_at_ref_s=fine["correction_s"],
                  offset_sigma_s=fine["sigma_s"], t_ref_s=fine["t_ref_s"])
    if drift:
        timing.update(drift_applied=True, drift_ppm=k, drift_sigma_ppm=fine["drift_sigma_ppm"])
    return t + fine["correction_s"] + 1e-6 * k * (t - fine["t_ref_s"])


def innovation_times(ekf, t, t_stamp, gyro, accel, obs, kind, rig, init, timing,
                     max_session_s=INNOVATIONS_MAX_SESSION_S,
                     significance=3.0, min_offset=5e-5, min_drift=5.0, uncertain_ppm=20.0, share=None, suspect=False,
                     screen_level=0.05):
    """IMU times after the innovation-based offset and drift (its cost is three forward passes on a
    session whose clock the earlier stages put right, about twenty where they left a drift of a few
    hundred ppm; most without their own preintegration). On sessions of more than ``max_session_s``
    s of filtering only when the earlier stages applied a drift (``timing["drift_applied"]``): its
    error, the rotation-based estimate's own, grows with the distance from the session's middle,
    and the innovations pin it several times better (left-forehand, 20 strokes, 63 s, +200 ppm: the
    fine drift −214.6 ± 18.6 ppm, 0.46 ms off at the session's ends, 7x the nominal orientation
    error with the mount known; the innovations: −200.5 ppm, 1.00x, 0.6 s CPU), or when the fine drift
    left unapplied is screened at ``screen_level`` (``timing["drift_screen_p"]``, its p-value on the
    times :func:`refined_times` returned: a drift short of the long sessions' level to be applied on
    its own, which the innovations confirm or undo; seed 3, +60 ppm: −89 ± 28 ppm, p 0.013, only the
    offset applied: 9.7x nominal, the drift not named; with the innovations −59.3 ppm, 1.04x; on a
    fault-free session it runs with the screen's level, 5 %); an offset applied alone, with no sign
    of a drift, is left as the rotation found it, since confirming it costs passes over the whole long
    session (BROAD, 194 s, a real offset of about 3 ms: 13 → 36 s CPU, 0.130 → 0.127°); and when
    ``suspect``: the check of session.json's mount rotation found a difference on these times, which a
    clock error the rotation left explains as well (left-forehand, 20 strokes, seed 3, +50 ppm: the fine
    drift −77 ± 28 ppm, p 0.02, not applied; the check then corrected the mount by 0.33°, 12.7x nominal,
    the drift not named), so the timing gets to explain it first. Run again (``timing`` already holds
    ``innovations``; :func:`mocap.fusion.fuse` runs it while a pass moves the times, at most
    ``TIMING_PASSES`` times): the line of the latest pass that moved the times is ``innovations``
    (``innovations_first``: the first pass's, ``innovation_passes_applied`` how many moved them), a
    later pass that did not move them is ``innovations_check``.

    Applied when the offset correction is at least ``min_offset`` s and ``significance`` sigmas or
    the drift correction at least ``min_drift`` ppm and ``significance`` sigmas, and the
    innovations got smaller; then ``timing`` holds the total correction (all stages) as one line in
    the IMU stamps: ``offset_s`` = ``offset_at_ref_s`` at ``t_ref_s``, ``drift_ppm``. When that total
    passes neither test (the innovations undid an earlier stage), the IMU stamps are returned and
    nothing is applied. A drift whose
    sigma exceeds ``uncertain_ppm`` is flagged ``drift_uncertain`` (a warning). ``share``
    (:class:`mocap.fusion.SharedPreintegration`): keeps the preintegration of the run on ``t`` itself
    for the caller's final pass (used only when the times are returned unchanged)."""
    if t[-1] - init.t > max_session_s and not (suspect or timing.get("drift_applied")
                                               or timing.get("drift_screen_p", 1.0) < screen_level):
        return t
    est = innovation_timing(ekf, t, gyro, accel, obs, kind, rig, init, share=share)
    est["applied"] = False
    first = timing.get("innovations")
    if first is not None:           # a later pass (on the filter prepared for the last one's times): the last kept
        timing["innovations_check"] = est
    else:
        timing["innovations"] = est
    if not est["identified"]:
        return t
    sd, sk = est["offset_sigma_s"], est["drift_sigma_ppm"]
    offset = abs(est["offset_s"]) >= max(min_offset, significance * sd)
    drift = abs(est["drift_ppm"]) >= max(min_drift, significance * sk)
    if first is None:
        timing["drift_uncertain"] = bool(sk > uncertain_ppm)
    if not ((offset or drift) and est["cost_after"] < est["cost_before"]):
        return t
    est["applied"] = True
    timing["innovation_passes_applied"] = timing.get("innovation_passes_applied", 0) + 1
    if first is not None:           # a later pass moved the times: its line is the one reported
        timing["innovations"] = est
        timing.setdefault("innovations_first", first)
        timing.pop("innovations_check")
        timing["drift_uncertain"] = bool(sk > uncertain_ppm)
    t_new = t + est["offset_s"] + 1e-6 * est["drift_ppm"] * (t - est["t_ref_s"])
    slope, at_ref = np.polyfit(t_stamp - est["t_ref_s"], t_new - t_stamp, 1)
    if abs(at_ref) < max(min_offset, significance * sd) and abs(1e6 * slope) < max(min_drift, significance * sk):
        # the innovations undo the earlier stages' correction: in all, the clocks agree (no warnings that
        # cancel each other, e.g. 'offset -0.0 ± 0.0 ms' and 'drift -1 ± 3 ppm applied')
        est["applied"] = False
        timing.update(applied=False, drift_applied=False, offset_s=float(at_ref), offset_at_ref_s=float(at_ref),
                      t_ref_s=est["t_ref_s"], offset_sigma_s=sd,
                      drift_ppm=1e6 * float(slope), drift_sigma_ppm=sk, method=_with_innovations(timing))
        return t_stamp
    timing.update(applied=True, offset_s=float(at_ref), offset_at_ref_s=float(at_ref), t_ref_s=est["t_ref_s"],
                  offset_sigma_s=sd, method=_with_innovations(timing))
    if abs(1e6 * slope) >= max(min_drift, significance * sk) or timing.get("drift_applied"):
        timing.update(drift_applied=True, drift_ppm=1e6 * float(slope), drift_sigma_ppm=sk)
    return t_new


def _with_innovations(timing) -> str:
    """The timing's method with the innovations (once, on a second pass too)."""
    method = timing.get("method", "gyro")
    return method if method.endswith("+ innovations") else f"{method} + innovations"


def timing_warnings(timing, info) -> None:
    """Warnings for the time offset / drift: not identified, or applied (final values)."""
    if not timing["identified"]:
        warn(info, "time_offset_unidentified", f"IMU-optical time offset not identified within "
             f"±{timing['search_s']:g} s ({timing['pairs']} rotating frame pairs): fused as if the clocks agreed",
             timing["pairs"])
    if timing["applied"]:
        sd = (timing.get("innovations", {}).get("offset_sigma_s") if timing.get("innovations", {}).get("applied")
              else None) or timing.get("refinement", {}).get("sigma_s") or timing.get("offset_sigma_s")
        warn(info, "time_offset_applied", f"IMU clock offset {1e3 * timing['offset_s']:+.1f}"
             + (f" ± {1e3 * sd:.1f}" if sd is not None else "") + f" ms found ({timing.get('method', 'gyro')}) and "
             "applied (true time = IMU stamp + offset)", timing["offset_s"])
    if timing.get("drift_uncertain"):
        k = timing["innovations"]
        warn(info, "clock_drift_uncertain", f"IMU clock drift not identified: {k['drift_ppm']:+.0f} ± "
             f"{k['drift_sigma_ppm']:.0f} ppm (best estimate" + (", applied)" if k["applied"] else ", not applied)"),
             k["drift_sigma_ppm"])
    if timing["drift_applied"]:
        warn(info, "clock_drift_applied", f"IMU clock drift {timing['drift_ppm']:+.0f} ± "
             f"{timing['drift_sigma_ppm']:.0f} ppm found and applied", timing["drift_ppm"])


def _drift_identified(timing, significance=5.0, min_ppm=20.0, min_improvement=0.02) -> bool:
    """A drift is applied when significant, large enough to matter and lowering the mismatch."""
    if not timing["identified"] or "drift_ppm" not in timing:
        return False
    k, sk = abs(timing["drift_ppm"]), timing["drift_sigma_ppm"]
    return bool(k >= min_ppm and k >= significance * sk
                and timing["rms_rad_with_drift"] <= (1 - min_improvement) * timing["rms_rad"])
