"""Which IMU mount the filter uses: the innovation-based refinement, check and slip resolution.

After the noise calibration, :func:`refined_rig` decides from the filter's innovations:

- a mount rotation or lever arm corrected before the filter (fusion.json ``imu_mount_rotation`` /
  ``lever_arm`` ``applied``) is refined (:func:`mocap.fusion._mount_refinement.refine_mount`), and
  a refined rotation that is session.json's with an axis slip, within its covariance, becomes
  exactly that, and one consistent with session.json's own is withdrawn
  (:func:`mocap.fusion._mount_slip.axis_slip`);
- otherwise session.json's mount rotation itself is checked on a window
  (:func:`mocap.fusion._mount_check.check_stated_mount`): reported as consistent within its
  sigmas, or, when the data identify a difference, refined and corrected with a warning.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..base import rotations as quat
from ._mount_check import check_stated_mount
from ._mount_refinement import refine_mount
from ._mount_rotation import prefilter_correction_message
from ._mount_slip import axis_slip, hidden_turns, symmetry_turn
from ._warnings import warn


def _deg(v, k=3):
    return np.round(np.rad2deg(np.asarray(v, float)), k).tolist()


def _slipped(est, paddle, typed_q):
    """``paddle`` with its rotation resolved to ``typed_q`` with an axis slip when that fits ``est``."""
    cov = est["covariance"][:3, :3]
    slip = axis_slip(quat.to_matrix(np.asarray(paddle.imu_quaternion, float)), cov, quat.to_matrix(typed_q))
    est["axis_slip"] = slip or {"found": False}
    if slip is None:
        return paddle
    slip["found"] = True
    return replace(paddle, imu_quaternion=quat.from_matrix(slip.pop("R")))


def how_slipped(slip) -> str:
    """The words of a warning for an axis slip (:func:`mocap.fusion._mount_slip.axis_slip`) found, or ''."""
    return (f"; it is session.json's with an axis slip of {np.round(slip['slip_rotvec_deg'], 1).tolist()} deg "
            f"({slip['frame']} frame, chi2 {slip['chi2']:.1f}), used exactly") if slip.get("found") else ""


def orientation_sigma_deg(est) -> float | None:
    """The uncertainty the refined mount rotation leaves in the fused paddle orientation (deg RMS, the
    root of the trace of its covariance), or None when the mount used is exact (an axis slip of
    session.json's, or session.json's own: ``est["axis_slip"]``).

    The filter's sensor orientation does not depend on the mount (the accelerometer against the optical
    positions pins it), and the paddle orientation is it turned by the mount: an error of the mount is a
    constant offset of the fused orientation in the paddle frame, about as large as the mount's error. So a
    mount found from a session is only as good as that session's optical orientations averaged (on a
    20 s fast session about 0.05°, against a fused error of 0.02-0.03° with the mount known).
    """
    slip = est.get("axis_slip", {})
    if slip.get("found") or slip.get("identity"):
        return None
    return float(np.rad2deg(np.sqrt(max(float(np.trace(est["covariance"][:3, :3])), 0.0))))


def _rotation_warnings(info, est, paddle, typed_q, stated_check) -> None:
    """The warning of a refined (or, after the check, corrected; or withdrawn) mount rotation. A
    provisional correction before the filter (fusion.json ``imu_mount_rotation.provisional``) is
    announced here, once refined: as corrected, naming the whole difference from session.json's, or
    (withdrawn) not at all: session.json's mount fits the innovations."""
    d, s = est["rotation_correction_rad"], est["rotation_sigma_rad"]
    q = np.round(paddle.imu_quaternion, 5).tolist()
    slip = est.get("axis_slip", {})
    sigma = est.get("orientation_sigma_deg")
    inherits = "" if sigma is None else (f"; the fused orientation inherits its uncertainty, {sigma:.3f} deg RMS (a "
                                         f"constant offset in the paddle frame: only the optical orientations pin "
                                         f"it, better in a longer session)")
    if info.get("imu_mount_rotation", {}).get("provisional") and not stated_check:
        info["imu_mount_rotation"]["withdrawn"] = bool(slip.get("identity"))
        if not slip.get("identity"):
            angle = float(np.rad2deg(quat.angle_between(typed_q, paddle.imu_quaternion)))
            warn(info, "imu_mount_rotation_corrected", f"the IMU mount rotation in session.json (paddle.imu.quaternion "
                 f"{np.round(typed_q, 5).tolist()}) disagrees with the data by {angle:.3f} deg (estimated from the gyro "
                 f"against the optical rotations, refined from the filter's innovations by {_deg(d)} ± {_deg(s)} deg, "
                 f"sensor frame); used {q}{how_slipped(slip)}{inherits}", angle)
        return
    if slip.get("identity"):
        warn(info, "imu_mount_rotation_withdrawn", f"the IMU mount rotation estimated before the filter, refined from "
             f"the filter's innovations, fits session.json's (chi2 {slip['chi2']:.1f}, "
             f"{np.rad2deg(np.linalg.norm(slip['difference_rad'])):.3f} deg): session.json's {q} used", 0.0)
        return
    how = how_slipped(slip)
    if stated_check:
        angle = float(np.rad2deg(np.linalg.norm(d)))
        warn(info, "imu_mount_rotation_corrected", f"the IMU mount rotation in session.json (paddle.imu.quaternion "
             f"{np.round(typed_q, 5).tolist()}) disagrees with the filter's innovations by {_deg(d)} ± {_deg(s)} "
             f"deg (sensor frame, {angle:.3f} deg); used {q}{inherits}", angle)
    else:
        warn(info, "imu_mount_rotation_refined", f"IMU mount rotation refined from the filter's innovations by "
             f"{_deg(d)} ± {_deg(s)} deg (sensor frame); used {q}{how}{inherits}",
             float(np.rad2deg(np.linalg.norm(d))))


def mount_check_pending(info) -> bool:
    """Whether a deferred check of session.json's mount rotation found a difference (fusion.json
    ``imu_mount_rotation.stated_check``): it is corrected once the IMU times are settled."""
    check = info.get("imu_mount_rotation", {}).get("stated_check", {})
    return bool(check.get("differs") and check.get("deferred"))


def untested_mount_warning(info, check) -> None:
    """Warn (``imu_mount_rotation_unchecked``) when the check of session.json's mount rotation
    (:func:`mocap.fusion._mount_check.check_stated_mount`'s result ``check``) could not test it: no
    informative innovations, or a step beyond its linearisation. The mount is then used as typed,
    unverified, and the user is told so rather than nothing."""
    if check.get("identified") and "chi2" in check:
        return
    why = ("the filter's innovations do not identify it" if "chi2" not in check else
           f"the innovations point {check['angle_deg']:.1f} deg away, beyond what one linearisation can test")
    warn(info, "imu_mount_rotation_unchecked", f"the IMU mount rotation in session.json could not be checked "
         f"against the data ({why}): used as typed, unverified; check paddle.imu.quaternion",
         check.get("angle_deg"))


def settled_mount_check(ekf, t, gyro, accel, obs, kind, rig, noise, info) -> None:
    """The check of session.json's mount rotation that :func:`refined_rig` left to be run once the
    IMU times are settled (``stated_check.pending``; no lever arm refined with it), on the same
    filter, data and rig it would have run on: recorded as deferred (a difference found is
    corrected by the caller, :func:`mount_check_pending`). When the timing moved the IMU times the
    caller runs :func:`refined_rig` again instead, and this check is not run at all (4 filter runs
    saved)."""
    rot_info = info.get("imu_mount_rotation", {})
    if not rot_info.get("stated_check", {}).get("pending"):
        return
    rot_info["stated_check"] = check_stated_mount(ekf, t, gyro, accel, obs, kind, rig, noise, lever=False)
    rot_info["stated_check"]["deferred"] = True
    untested_mount_warning(info, rot_info["stated_check"])


def refined_rig(ekf, t, gyro, accel, obs, kind, rig, noise, info, defer_check=False, restart_on_turn=False):
    """The rig with its IMU mount refined from the innovations, or None (mount unchanged).

    Refines where an estimate before the filter corrected the mount (fusion.json
    ``imu_mount_rotation`` / ``lever_arm`` ``applied``); with the mount-rotation estimate on
    (``imu_mount_rotation`` present) and not applied, checks session.json's rotation first
    (``imu_mount_rotation.stated_check``) and refines it only when the check finds a difference.
    Records fusion.json ``mount_refinement`` and, when applied, a warning per refined quantity
    (``imu_mount_rotation_refined``, ``_corrected`` or ``_withdrawn``, ``lever_arm_refined``)
    with the values used. ``defer_check``: the IMU times may still change (the innovation-based
    timing is to come, and a clock error looks like a mount error to the check): a difference
    found is recorded (``stated_check.deferred``, :func:`mount_check_pending`), not corrected; a
    check with no lever arm refined is not run yet but left ``pending`` (:func:`settled_mount_check`
    runs it when the times stay as they are; when they move, everything is run again on them).
    ``restart_on_turn``: a refined lever arm that is the marker layout's symmetry turning session.json's
    IMU position raises :class:`LayoutTurn` (else it is the warning ``imu_mount_rotation_ambiguous``)."""
    rot_info = info.get("imu_mount_rotation")
    if rot_info is not None:
        _hidden_turn_warning(info, rig.paddle)
    rotation = bool(rot_info is not None and rot_info.get("applied"))
    lever = bool(info.get("lever_arm", {}).get("applied"))
    stated_check = rot_info is not None and not rotation
    if stated_check and defer_check and not lever:      # on the settled times only (settled_mount_check)
        rot_info["stated_check"] = {"pending": True, "deferred": True}
        return None
    if stated_check:         # with a corrected lever arm, jointly with it (the two are coupled)
        rot_info["stated_check"] = check_stated_mount(ekf, t, gyro, accel, obs, kind, rig, noise, lever=lever)
        rot_info["stated_check"]["deferred"] = bool(defer_check)
        rotation = rot_info["stated_check"]["differs"] and not defer_check
        untested_mount_warning(info, rot_info["stated_check"])
    if not (rotation or lever):
        return None
    est = refine_mount(ekf, t, gyro, accel, obs, kind, rig, noise, rotation=rotation, lever=lever)
    paddle = est.pop("paddle", None)
    est["applied"] = est["identified"]
    info["mount_refinement"] = est
    if not est["applied"]:
        if rotation and rot_info.get("provisional") and not stated_check:     # unconfirmed: the estimate stands
            warn(info, "imu_mount_rotation_corrected", prefilter_correction_message(rot_info) + " (the filter's "
                 "innovations could not refine it)", rot_info["angle_deg"])
        if stated_check and rotation:
            c = rot_info["stated_check"]
            warn(info, "imu_mount_rotation_suspect", f"the IMU mount rotation in session.json disagrees with the "
                 f"filter's innovations by {c['angle_deg']:.3f} deg (chi2 {c['chi2']:.1f}) but could not be refined "
                 f"from them: used as stated", c["angle_deg"])
        return None
    if rotation:
        typed_q = np.asarray(rot_info["quaternion_stated"] if rot_info else rig.paddle.imu_quaternion, float)
        if not stated_check:
            paddle = _slipped(est, paddle, typed_q)
        est["quaternion_used"] = paddle.imu_quaternion
        est["orientation_sigma_deg"] = orientation_sigma_deg(est)
        _rotation_warnings(info, est, paddle, typed_q, stated_check)
    if lever:
        d, s = 1e3 * est["lever_correction_paddle_m"], 1e3 * est["lever_sigma_m"]
        est["imu_position_used_m"] = paddle.imu_position
        warn(info, "lever_arm_refined", f"IMU lever arm refined from the filter's innovations by "
             f"{np.round(d, 2).tolist()} ± {np.round(s, 2).tolist()} mm (paddle frame); used "
             f"{np.round(1e3 * paddle.imu_position, 2).tolist()} mm", 1e-3 * float(np.linalg.norm(d)))
        _symmetric_turn(info, paddle, restart_on_turn)
    return replace(rig, paddle=paddle)


class LayoutTurn(Exception):
    """session.json's IMU mount rotation is off by a symmetry turn of the marker layout: the optical
    stage labelled the markers in the turned paddle frame (it tells the layout's labellings apart by
    the IMU's up seen through the typed mount), so the recording is fused again from the start with
    the mount rotation turned back (:func:`refined_rig` raises it; :func:`mocap.fusion.fuse` catches it).

    Attributes
    ----------
    quaternion : ndarray (4,)
        The mount rotation (sensor → paddle) to fuse with: ``Sᵀ R_used``.
    turn : dict
        :func:`mocap.fusion._mount_slip.symmetry_turn`'s result, plus ``quaternion_first_pass`` (the
        rotation the first pass used), ``imu_position_refined_m`` (the lever arm that showed it,
        paddle frame, m) and ``first_pass_warnings`` (codes).
    """

    def __init__(self, quaternion, turn):
        super().__init__("IMU mount rotation off by the marker layout's symmetry")
        self.quaternion, self.turn = quaternion, turn

    def recording(self, rec):
        """``rec`` with the turned mount rotation (its lever arm session.json's)."""
        paddle = replace(rec.rig.paddle, imu_quaternion=self.quaternion)
        return replace(rec, rig=replace(rec.rig, paddle=paddle))


def layout_turn_warning(info, turn: LayoutTurn, stated_q) -> None:
    """Record a mount rotation turned by the layout's symmetry (fusion.json ``layout_turn``) and warn,
    naming both mounts that fit the data (``stated_q``: session.json's rotation, sensor → paddle)."""
    t = turn.turn
    first, used = np.asarray(t["quaternion_first_pass"], float), np.asarray(turn.quaternion, float)
    angle = lambda a, b: float(np.rad2deg(quat.angle_between(a, b)))                                    # noqa: E731
    info["layout_turn"] = {**{k: v for k, v in t.items() if k != "S"}, "quaternion_stated": stated_q,
                           "quaternion_used": used, "angle_from_stated_deg": angle(stated_q, used)}
    q5 = lambda q: np.round(q, 5).tolist()                                                                # noqa: E731
    was = (f"session.json's {q5(stated_q)}" if angle(stated_q, first) < 1e-4 else
           f"session.json's {q5(stated_q)} as corrected from the data to {q5(first)}")
    warn(info, "imu_mount_rotation_corrected", f"the lever arm found from the data is session.json's IMU position "
         f"turned by the marker layout's {t['angle_deg']:.0f} deg symmetry (about {np.round(t['rotvec_deg'], 1).tolist()} "
         f"deg, paddle frame; {1e3 * t['distance_m']:.1f} mm from it): the IMU mount rotation ({was}) is off by that "
         f"turn, and the markers were labelled in the turned paddle frame. Fused again with {q5(used)} and "
         f"session.json's position ({angle(stated_q, used):.2f} deg from session.json's rotation). The markers cannot "
         f"tell the two apart: if paddle.imu.position is what is wrong, the mount is {q5(first)} with position "
         f"{np.round(1e3 * np.asarray(t['imu_position_refined_m']), 1).tolist()} mm and the paddle frame turned by the "
         f"symmetry; check paddle.imu in session.json", info["layout_turn"]["angle_from_stated_deg"])


def _hidden_turn_warning(info, paddle) -> None:
    """Warn (``imu_mount_rotation_unverifiable``) when the marker layout has a symmetry turn that
    leaves the IMU position in place (:func:`mocap.fusion._mount_slip.hidden_turns`): a mount
    rotation typed off by it would go unnoticed."""
    turns = hidden_turns(paddle.markers, paddle.imu_position)
    if turns:
        angles = [float(np.linalg.norm(r)) for r in turns]
        warn(info, "imu_mount_rotation_unverifiable", f"the marker layout is symmetric under "
             f"{len(turns)} turn(s) ({', '.join(f'{a:.0f} deg' for a in angles)}, first about "
             f"{np.round(turns[0], 1).tolist()} deg, paddle frame) that leave the IMU position in place: the "
             f"markers are labelled through the IMU mount, so a paddle.imu.quaternion typed off by such a turn "
             f"cannot be found from the data and would turn the whole trajectory; check it", max(angles))


def _symmetric_turn(info, paddle, restart) -> None:
    """When the lever-arm correction is the marker layout's symmetry turning session.json's IMU position
    (:func:`mocap.fusion._mount_slip.symmetry_turn`), the mount rotation is typed off by that turn:
    :class:`LayoutTurn` is raised when ``restart`` (fuse again with it turned back), else it is a
    warning (``imu_mount_rotation_ambiguous``: a second turn after the restart)."""
    lev = info["lever_arm"]
    typed = np.asarray(lev["imu_position_used_m"], float) - np.asarray(lev["correction_paddle_m"], float)
    turn = symmetry_turn(paddle.markers, typed, paddle.imu_position)
    info["mount_refinement"]["symmetry_turn"] = {k: v for k, v in (turn or {"found": False}).items() if k != "S"}
    if turn is None:
        return
    R_used = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
    q_turned = quat.from_matrix(turn["S"].T @ R_used)
    if restart:
        raise LayoutTurn(q_turned, {**turn, "quaternion_first_pass": np.asarray(paddle.imu_quaternion, float),
                                    "imu_position_refined_m": np.asarray(paddle.imu_position, float),
                                    "first_pass_warnings": [w["code"] for w in info.get("warnings", [])]})
    warn(info, "imu_mount_rotation_ambiguous", f"the lever-arm correction turns session.json's IMU position by "
         f"the marker layout's {turn['angle_deg']:.0f} deg symmetry (about {np.round(turn['rotvec_deg'], 1).tolist()} "
         f"deg, paddle frame) again after the mount rotation was turned back: the IMU mount is one of "
         f"{np.round(paddle.imu_quaternion, 5).tolist()} (position {np.round(1e3 * paddle.imu_position, 1).tolist()} mm) "
         f"and {np.round(q_turned, 5).tolist()} (position {np.round(1e3 * typed, 1).tolist()} mm), which the markers "
         f"cannot tell apart (the trajectory is the paddle turned by it); check paddle.imu in session.json",
         turn["angle_deg"])
