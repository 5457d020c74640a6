"""Optical tracking: from a recording's optical stream to paddle poses and observations for fusion.

Three inputs (recording v1): ``markers.csv`` (unlabelled 2-D blobs per camera: correspondence →
triangulation → labelling → pose), ``markers3d.csv`` (labelled 3-D markers → Kabsch pose) or
``poses.csv`` (poses as they are). The result, :class:`OpticalObservations`, carries per-frame
poses, labelled 3-D markers and, for the fusion filter, labelled raw pixel observations — also in
frames where only one or two markers, or only one camera, saw the paddle.

Frames of different cameras are grouped by time: rows within a quarter of the nominal frame period
(``optical.rate_hz``) form one multi-camera frame, whose time is the mean of its camera times;
staggered triggers are grouped by trigger cycle (:func:`group_camera_rows`). The triangulation
assumes the cameras of a frame saw the paddle at one instant, as in Lai & Tsay's software-triggered
rig: with staggered triggers it holds at rests and fails (no candidates) in fast motion. ``info``
reports ``camera_time_offsets_s`` (each camera's trigger offset from the first, found in the
timestamps), ``max_camera_time_offset_s`` and ``mean_cameras_per_frame``; the observations keep
every camera's own time (``camera_t``), and the fusion filter updates with each camera's pixels at
that time (:meth:`OpticalObservations.per_camera`).
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..base import InputError
from ..io import layout_ambiguity
from ._labelling import MarkerLabeller, label_by_prediction, triad_rotation
from ._pose import kabsch, pose_from_markers, refine_pose_reprojection
from ._observations import OpticalObservations, blob_table, group_times
from ._gravity import rest_up_direction
from ._consistency import inconsistent_poses
from ._pose_prior import repose_weak
from ._stagger import stagger_motion
from ._blocks import blocks, correspond_in_blocks, undistort_in_blocks
from ._prediction import interpolate_poses, predict_from_neighbours


def _pixel_sigma(obs_blob, rms_px, full) -> float:
    """Per-coordinate pixel noise (px) from the residuals of fully labelled frames: σ² = Σ|r|² / (2 n_obs − 6)."""
    n_obs = (obs_blob >= 0).sum((1, 2)).astype(float)
    est = rms_px ** 2 * n_obs / np.maximum(2 * n_obs - 6, 1)
    use = full & (n_obs > 3) & np.isfinite(est)
    sigma = float(np.sqrt(np.median(est[use]))) if use.any() else 0.25
    return max(sigma, 0.05)


class OpticalTracker:
    """markers.csv blobs → labelled markers, poses and pixel observations.

    Parameters
    ----------
    epipolar_gate : float
        Epipolar distance accepted for a cross-camera match (px).
    reprojection_gate : float
        Distance accepted when a candidate collects a third camera's blob (px).
    max_rms : float
        Largest RMS reprojection error of a triangulated candidate (px).
    sigma_distance : float
        Standard deviation of a triangulated inter-marker distance (m), for labelling.
    distance_gate : float
        Largest accepted inter-marker distance error (m).
    refine : bool
        Refine each Kabsch pose by Gauss–Newton on the reprojection error over all views.
    pixel_gate : float
        Largest distance (px) between a blob and a marker projected from the frame's pose for the
        blob to be kept as that marker's pixel observation (frames where the marker was not
        triangulated).
    predicted_pixel_gate : float
        The same for frames whose pose is predicted from neighbouring frames (px); the nearest blob
        must also be at most half as far as the next one.
    max_gap : int
        Partial frames are posed by growing the posed set from its edges for up to this many frames;
        remaining gap frames of at most this length are labelled from interpolated poses.
    prediction_gate : float
        Largest distance (m) of a triangulated point from a predicted marker to take its label; a
        pose from a prediction must land within twice this distance of it.
    outlier_px : float
        Largest raw-pixel residual of any observation from its frame's fitted pose; a labelled
        marker that violates it (a ghost match) is dropped and the frame re-posed from the rest.
    pixel_sigma : float, optional
        Pixel noise (px) for ``pose_cov``; default: estimated from the residuals.
    max_stagger_motion : float
        Largest marker motion (m) over a frame's camera-time spread for its triangulation to count
        (staggered triggers; :func:`~mocap.optical._stagger.stagger_motion`).
    max_partial_sigma : float
        Largest rotation standard deviation (rad) of a partial frame's pose from its pixels alone on
        a symmetric layout (``track(symmetric=True)``); a weaker one is re-posed with its neighbours'
        orientation prior and kept when that prior rules out every other labelling.
    link_runs : bool
        Link the labeller's runs through the predicted orientation and leave ambiguous runs
        unlabelled (default); False: every run takes its best anchor by distances and LED cones
        alone (the labeller before run linking).
    """

    _led_axis = None
    _led_half_angle = np.pi

    def __init__(self, epipolar_gate=2.0, reprojection_gate=2.5, max_rms=2.0, sigma_distance=0.0015,
                 distance_gate=0.012, refine=True, pixel_gate=3.0, predicted_pixel_gate=15.0, max_gap=10,
                 prediction_gate=0.03, outlier_px=1.5, pixel_sigma=None, max_stagger_motion=0.003,
                 max_partial_sigma=np.deg2rad(1.0), link_runs=True):
        self.epipolar_gate = epipolar_gate
        self.reprojection_gate = reprojection_gate
        self.max_rms = max_rms
        self.sigma_distance = sigma_distance
        self.distance_gate = distance_gate
        self.refine = refine
        self.pixel_gate = pixel_gate
        self.predicted_pixel_gate = predicted_pixel_gate
        self.max_gap = max_gap
        self.prediction_gate = prediction_gate
        self.outlier_px = outlier_px
        self.pixel_sigma = pixel_sigma
        self.max_stagger_motion = max_stagger_motion
        self.link_runs = link_runs
        self.max_partial_sigma = max_partial_sigma

    def track(self, rig, t: np.ndarray, uv: np.ndarray, up_body: np.ndarray | None = None,
              camera_t: np.ndarray | None = None, symmetric: bool = False) -> OpticalObservations:
        """Track the paddle through blob frames.

        Parameters
        ----------
        rig : Rig
        t : ndarray, shape (F,)
            Frame times (s).
        uv : ndarray, shape (F, C, B, 2)
            Raw blob pixels (NaN = no blob), cameras in ``rig.cameras`` order.
        up_body : ndarray, shape (F, 3), optional
            Measured up direction, paddle frame (see :meth:`MarkerLabeller.label`).
        camera_t : ndarray, shape (F, C), optional
            Each camera's own capture time (s): frames whose markers moved more than
            ``max_stagger_motion`` over the spread of their camera times get no pose and no labels.
        symmetric : bool
            The layout is ambiguous by distances (:func:`mocap.io.layout_warning`): a partial
            frame's labels then rest on the prediction alone: a pose weaker than
            ``max_partial_sigma`` is re-posed with its neighbours' orientation prior and kept only when
            that prior rules out every other labelling of its markers.

        Returns
        -------
        OpticalObservations
        """
        cams = rig.cameras
        paddle = rig.paddle
        paddle.check_geometry()
        self._led_axis, self._led_half_angle = paddle.led_axis, paddle.led_half_angle
        model = paddle.markers
        F, C, B, _ = uv.shape
        M = len(model)
        xy = undistort_in_blocks(cams, uv)                                          # (F,C,B,2)
        cand = correspond_in_blocks(cams, xy, self.epipolar_gate, self.reprojection_gate, self.max_rms)
        labeller = MarkerLabeller(model, sigma=self.sigma_distance, gate=self.distance_gate, cameras=cams,
                                  led_axis=paddle.led_axis, led_half_angle=paddle.led_half_angle)
        lab = labeller.label(cand.frame, cand.X, cand.views, F, cand.rms, t=t if self.link_runs else None,
                              up_body=up_body)
        markers = lab.markers
        full = (lab.candidate >= 0).sum(1) >= 3                  # any 3 labelled markers give a pose
        # pixel observations of the triangulated, labelled markers
        obs_blob = np.full((F, C, M), -1, dtype=int)
        ci = np.where(lab.candidate >= 0, lab.candidate, 0)
        vb = cand.views[ci] if len(cand.frame) else np.full((F, M, C), -1)
        obs_blob[:] = np.where((lab.candidate >= 0)[..., None], vb, -1).transpose(0, 2, 1)
        # poses of fully labelled frames
        R, tt = self._initial_poses(model, markers, full)
        H = np.zeros((F, 6, 6))
        rms_px = np.full(F, np.nan)
        ghosts = np.zeros(0, dtype=int)
        if self.refine:
            R, tt, H, rms_px = self._refine(R, tt, model, cams, xy, obs_blob, full)
            ghosts = self._drop_ghosts(cams, uv, obs_blob, R, tt, model, full, markers, lab.candidate)
        p = np.where(full[:, None], tt, np.nan)
        q = np.full((F, 4), np.nan)
        if full.any():
            q[full] = quat.from_matrix(R[full])
        state = dict(p=p, q=q, H=H, rms=rms_px, markers=markers, obs=obs_blob,
                     used=self._used_candidates(len(cand.frame), lab.candidate, ghosts))
        posed = self._grow_partial(t, full, cams, model, uv, xy, cand, state)
        # pixel observations in posed frames for markers not triangulated there
        self._pixel_observations(cams, uv, obs_blob, p, q, np.flatnonzero(posed), model)
        moved = self._drop_moved(t, camera_t, state, posed)
        full_pose = posed
        sigma = self.pixel_sigma if self.pixel_sigma is not None else _pixel_sigma(obs_blob, rms_px, full)
        cov = np.full((F, 6, 6), np.nan)
        posed_idx = np.flatnonzero(full_pose) if self.refine else np.zeros(0, int)
        for s in blocks(len(posed_idx)):
            ii = posed_idx[s]
            cov[ii] = sigma ** 2 * np.linalg.inv(H[ii] + 1e-12 * np.eye(6))
        weak = self._drop_weak(symmetric, full_pose, full, p, q, cov, lambda w: repose_weak(
            t, w, self._prior_frames(t, full_pose & ~w, q, cov), state, cov, model, cams, xy, sigma, self,
            lambda R_, t_, i_: self._residuals(cams, uv, state["obs"], R_, t_, model, i_)))
        odd = self._drop_inconsistent(t, full_pose, state, cov)
        f_, c_, m_ = np.nonzero(obs_blob >= 0)
        pix = (f_, c_, m_, uv[f_, c_, obs_blob[f_, c_, m_]])
        n_vis = np.isfinite(markers).all(-1).sum(1)
        info = {"frames": int(F), "frames_with_pose": int(full_pose.sum()),
                "frames_with_triangulated_pose": int(full.sum()), "candidates": int(len(cand.frame)),
                "partial_frames": int(((n_vis > 0) & ~full_pose).sum()), "pixel_observations": int(len(pix[0])),
                "ambiguous_frames": int(((lab.ambiguous | odd | weak) & ~full_pose).sum()),
                "inconsistent_poses_dropped": int(odd.sum()),
                "stagger_dropped_frames": int(moved.sum()), "weak_partial_poses_dropped": int(weak.sum()),
                "reprojection_rms_px": float(np.nanmedian(rms_px)) if np.isfinite(rms_px).any() else None,
                "pixel_sigma_px": sigma}
        return OpticalObservations(t, p, q, full_pose, markers, *pix, pose_cov=cov, source="markers", info=info)

    def _initial_poses(self, model, markers, full) -> tuple:
        """Poses ``(R (F,3,3), t (F,3))`` of the fully labelled frames from their 3-D markers (NaN elsewhere).

        Kabsch; three markers followed by the reprojection refinement start from the TRIAD rotation
        instead (exact without noise, a close start for Gauss–Newton, no SVD: many times faster).
        """
        if not (self.refine and len(model) == 3):
            return kabsch(model, np.where(full[:, None, None], markers, np.nan))
        R = np.full((len(full), 3, 3), np.nan)
        t = np.full((len(full), 3), np.nan)
        Y = markers[full]
        R[full] = triad_rotation(model, Y)
        t[full] = Y.mean(1) - R[full] @ model.mean(0)
        return R, t

    @staticmethod
    def _used_candidates(n_candidates: int, labelled: np.ndarray, ghosts: np.ndarray) -> np.ndarray:
        """Candidates already labelled or rejected as ghosts (never relabelled), mask (K,)."""
        used = np.zeros(n_candidates, dtype=bool)
        used[labelled[labelled >= 0]] = True
        used[ghosts] = True
        return used

    def _grow_partial(self, t, full, cams, model, uv, xy, cand, state) -> np.ndarray:
        """Partial frames (a marker missing in a camera, merged blobs, ...): grow the posed set frame by
        frame from its edges — predict from the posed neighbours, label by prediction, pose by
        reprojection error — then label the remaining gap frames from interpolated poses. Updates
        ``state`` in place; returns the posed mask (F,)."""
        p, q = state["p"], state["q"]
        F = len(full)
        posed = full.copy()
        tried = full.copy()
        for _ in range(self.max_gap):
            nb = np.zeros(F, dtype=bool)
            nb[1:] |= posed[:-1]
            nb[:-1] |= posed[1:]
            frontier = nb & ~tried
            if not frontier.any():
                break
            pp, qp = predict_from_neighbours(t, p, q, posed, frontier)
            good = self._partial_step(frontier, pp, qp, cams, model, uv, xy, cand, state)
            tried |= frontier
            posed |= good
        pi, qi, oi = interpolate_poses(t, p, q, posed, self.max_gap)
        rest = oi & ~tried
        if rest.any():
            posed |= self._partial_step(rest, pi, qi, cams, model, uv, xy, cand, state)
        return posed

    def _drop_weak(self, symmetric, posed, full, p, q, cov, repose) -> np.ndarray:
        """Symmetric layouts: partial frames whose rotation sigma exceeds ``max_partial_sigma`` are
        re-posed with their neighbours' orientation prior (``repose(mask)`` → mask re-posed, see
        :func:`~mocap.optical._pose_prior.repose_weak`: kept, with their covariance, when the prior
        makes their labelling certain); the others lose (in place) their poses, their pixel
        observations stay. Returns the mask of the poses dropped."""
        if not symmetric:
            return np.zeros(len(posed), dtype=bool)
        sd = np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2))
        weak = posed & ~full & ~(sd <= self.max_partial_sigma)
        if weak.any():
            weak &= ~repose(weak)
        posed &= ~weak
        p[weak], q[weak], cov[weak] = np.nan, np.nan, np.nan
        return weak

    @staticmethod
    def _prior_frames(t, ok, q, cov) -> np.ndarray:
        """The frames of ``ok`` (F,) that may lend a weak neighbour its orientation prior: those whose
        own neighbours do not rule them out (:func:`~mocap.optical._consistency.inconsistent_poses`)."""
        sd = np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2))
        return ok & ~inconsistent_poses(t, q, ok, sd)

    @staticmethod
    def _drop_inconsistent(t, posed, st, cov) -> np.ndarray:
        """Drop (in place) the poses, labels and pixel observations of frames whose orientation the
        neighbouring poses rule out (:func:`~mocap.optical._consistency.inconsistent_poses`); returns the mask."""
        sd = np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2))
        odd = inconsistent_poses(t, st["q"], posed, sd)
        posed &= ~odd
        st["p"][odd], st["q"][odd], st["markers"][odd], cov[odd] = np.nan, np.nan, np.nan, np.nan
        st["obs"][odd] = -1
        return odd

    def _drop_moved(self, t, camera_t, st, posed) -> np.ndarray:
        """Staggered cameras: drop (in place) the poses and labels of frames whose markers moved more
        than ``max_stagger_motion`` over the spread of the frame's camera times; returns their mask."""
        if camera_t is None:
            return np.zeros(len(t), dtype=bool)
        moved = stagger_motion(t, camera_t, st["markers"]) > self.max_stagger_motion
        posed &= ~moved
        st["p"][moved], st["q"][moved], st["markers"][moved] = np.nan, np.nan, np.nan
        st["obs"][moved] = -1
        return moved

    def _drop_ghosts(self, cams, uv, obs_blob, R, tt, model, full, markers, candidate) -> np.ndarray:
        """Drop ghost matches, in place; returns their candidate indices.

        A ghost match fits the distances but not the rigid body: its observations disagree with the
        fitted pose, so that marker is dropped and the frame left to the partial step.
        """
        res = self._residuals(cams, uv, obs_blob, R, tt, model, np.flatnonzero(full))
        bad_obs = res > self.outlier_px                                           # (n,C,M)
        fi = np.flatnonzero(full)[bad_obs.any((1, 2))]
        if not len(fi):
            return np.zeros(0, dtype=int)
        badm = bad_obs[bad_obs.any((1, 2))].any(1)                                # (k,M)
        ff, mm = np.nonzero(badm)
        ff = fi[ff]
        markers[ff, mm] = np.nan
        obs_blob[ff, :, mm] = -1
        ghosts = candidate[ff, mm]
        candidate[ff, mm] = -1
        full[fi] = False
        return ghosts

    def _partial_step(self, frames, pp, qp, cams, model, uv, xy, cand, st):
        """Label and (if possible) pose the ``frames`` (F,) from predicted poses ``pp, qp``; updates ``st``.

        Returns the mask of frames that got a pose.
        """
        M = len(model)
        F = len(frames)
        idx = np.flatnonzero(frames)
        good = np.zeros(F, dtype=bool)
        if len(idx) == 0:
            return good
        pred = np.full((F, M, 3), np.nan)
        pred[idx] = quat.rotate(qp[idx][:, None], model) + pp[idx][:, None]
        markers, obs_blob, used = st["markers"], st["obs"], st["used"]
        sel = np.flatnonzero(~used & frames[cand.frame]) if len(cand.frame) else np.zeros(0, int)
        lab3 = label_by_prediction(cand.frame[sel], cand.X[sel], pred, self.prediction_gate,
                                   taken=np.isfinite(markers).all(-1))
        k = sel[lab3 >= 0]
        markers[cand.frame[k], lab3[lab3 >= 0]] = cand.X[k]
        obs_blob[cand.frame[k], :, lab3[lab3 >= 0]] = cand.views[k]
        used[k] = True
        self._pixel_observations(cams, uv, obs_blob, pp, qp, idx, model, self.predicted_pixel_gate)
        ob = obs_blob[idx]                                                        # (n,C,M)
        n_cam = (ob >= 0).sum(1)                                                  # (n,M) views per marker
        can = ((n_cam > 0).sum(1) >= min(M, 3)) & ((n_cam >= 2).sum(1) >= 2) & self.refine   # any 3 markers
        if can.any():
            ii = idx[can]
            Ri = quat.to_matrix(qp[ii])
            Rp, tp, Hp, rp = self._refine(Ri, pp[ii], model, cams, xy[ii], obs_blob[ii], np.ones(len(ii), bool),
                                          iterations=5)
            # every observation must agree with the pose (a wrongly gated blob must not slip in)
            full_rp = np.full((F, 3, 3), np.nan)
            full_tp = np.full((F, 3), np.nan)
            full_rp[ii], full_tp[ii] = Rp, tp
            res = self._residuals(cams, uv, obs_blob, full_rp, full_tp, model, ii)
            ok = (rp < self.max_rms) & (res.max((1, 2)) < self.outlier_px) & \
                (np.linalg.norm(tp - pp[ii], axis=1) < 2 * self.prediction_gate)
            g = ii[ok]
            st["p"][g] = tp[ok]
            st["q"][g] = quat.from_matrix(Rp[ok])
            st["H"][g] = Hp[ok]
            st["rms"][g] = rp[ok]
            good[g] = True
        # 3-D labels made here must agree with the frame's pose (or, without one, closely with the
        # prediction); frames left without a pose keep only pixel observations close to the prediction
        kf, km = cand.frame[k], lab3[lab3 >= 0]
        gk = good[kf]
        ref = np.where(gk[:, None], quat.rotate(np.where(gk[:, None], st["q"][kf], quat.IDENTITY), model[km])
                       + np.where(gk[:, None], st["p"][kf], 0), pred[kf, km])                   # (k,3)
        off = ~(np.linalg.norm(markers[kf, km] - ref, axis=-1) < self.prediction_gate / 3)
        markers[kf[off], km[off]] = np.nan
        obs_blob[kf[off], :, km[off]] = -1
        bad = idx[~good[idx]]
        if len(bad):
            self._prune_pixels(cams, uv, obs_blob, pp, qp, bad, model, self.pixel_gate)
        return good

    def _refine(self, R, tt, model, cams, xy, obs_blob, full, iterations=3):
        """:func:`refine_pose_reprojection` of the frames with a start pose, a block at a time.

        Returns ``R (F,3,3), t (F,3), H (F,6,6), rms (F,)``; frames without a start pose: NaN
        (H zero), as the one-call form; only the ``full`` frames' labelled observations count.
        """
        F, C, M = obs_blob.shape
        R_out, t_out = np.full((F, 3, 3), np.nan), np.full((F, 3), np.nan)
        H_out, rms_out = np.zeros((F, 6, 6)), np.full(F, np.nan)
        idx = np.flatnonzero(np.isfinite(R).all((-1, -2)) & np.isfinite(tt).all(-1))
        for s in blocks(len(idx)):
            ii = idx[s]
            ob = obs_blob[ii]
            pts = xy[ii[:, None, None], np.arange(C)[None, :, None], np.where(ob >= 0, ob, 0)]   # (n,C,M,2)
            mask = (ob >= 0) & full[ii, None, None]
            R_out[ii], t_out[ii], H_out[ii], rms_out[ii] = refine_pose_reprojection(
                R[ii], tt[ii], model, cams, pts, mask, iterations=iterations)
        return R_out, t_out, H_out, rms_out

    def _residuals(self, cams, uv, obs_blob, R, t, model, idx):
        """Raw-pixel residuals (n,C,M) of the labelled observations of frames ``idx`` (0 where none)."""
        C, M = obs_blob.shape[1:]
        out = np.empty((len(idx), C, M))
        for s in blocks(len(idx)):
            ii = idx[s]
            ob = obs_blob[ii]
            b = np.where(ob >= 0, ob, 0)
            pts = uv[ii[:, None, None], np.arange(C)[None, :, None], b]             # (n,C,M,2)
            X = model @ np.swapaxes(R[ii], 1, 2) + t[ii][:, None]
            proj = np.stack([cam.project(X) for cam in cams], 1)
            out[s] = np.where(ob >= 0, np.nan_to_num(np.linalg.norm(pts - proj, axis=-1), nan=np.inf), 0.0)
        return out

    def _prune_pixels(self, cams, uv, obs_blob, p, q, idx, model, gate):
        """Drop pixel observations of frames ``idx`` farther than ``gate`` from the pose's projection."""
        C = obs_blob.shape[1]
        for s in blocks(len(idx)):
            ii = idx[s]
            X = quat.rotate(q[ii][:, None], model) + p[ii][:, None]
            ob = obs_blob[ii]
            b = np.where(ob >= 0, ob, 0)
            pts = uv[ii[:, None, None], np.arange(C)[None, :, None], b]
            proj = np.stack([cam.project(X) for cam in cams], 1)
            far = (ob >= 0) & ~(np.linalg.norm(pts - proj, axis=-1) < gate)
            obs_blob[ii] = np.where(far, -1, ob)

    def _pixel_observations(self, cams, uv, obs_blob, p, q, idx, model, gate=None):
        """Assign unlabelled blobs of frames ``idx`` to the nearest projected marker (in place).

        A blob is taken when it is within ``gate`` px of a marker's projection from pose ``(p, q)``,
        the next blob is at least twice as far, and no other marker claims it.
        """
        gate = self.pixel_gate if gate is None else gate
        for s in blocks(len(idx)):
            self._pixel_block(cams, uv, obs_blob, p, q, idx[s], model, gate)
        return obs_blob

    def _pixel_block(self, cams, uv, obs_blob, p, q, idx, model, gate):
        """:meth:`_pixel_observations` of one block of frames ``idx``."""
        B = uv.shape[2]
        n = len(idx)
        X = quat.rotate(q[idx][:, None], model) + p[idx][:, None]
        axis = quat.rotate(q[idx][:, None], self._led_axis) if self._led_axis is not None else None
        for c, cam in enumerate(cams):
            obs = obs_blob[idx, c]                                                    # (n,M)
            proj = cam.project(X)                                                     # (n,M,2)
            u = uv[idx, c]                                                            # (n,B,2)
            dx = u[:, None, :, 0] - proj[:, :, None, 0]                               # (n,M,B)
            dy = u[:, None, :, 1] - proj[:, :, None, 1]
            d = np.sqrt(dx ** 2 + dy ** 2)                                            # (n,M,B)
            d[~np.isfinite(d)] = np.inf
            if axis is not None:
                # a marker whose LED points away from this camera cannot be one of its blobs
                to = cam.center - X
                t0, t1, t2 = to[..., 0], to[..., 1], to[..., 2]
                cos = (axis[..., 0] * t0 + axis[..., 1] * t1 + axis[..., 2] * t2) / np.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
                d = np.where((cos < np.cos(min(np.pi, self._led_half_angle + np.deg2rad(5.0))))[..., None], np.inf, d)
            taken = np.zeros((n, B), dtype=bool)
            fi, mi = np.nonzero(obs >= 0)
            taken[fi, obs[fi, mi]] = True
            d = np.where(taken[:, None], np.inf, d)
            best = np.argmin(d, axis=2)                                               # (n,M)
            d1 = np.take_along_axis(d, best[..., None], 2)[..., 0]
            if B > 1:
                np.put_along_axis(d, best[..., None], np.inf, 2)                      # next-nearest blob
                d2 = d.min(2)
            else:
                d2 = np.full(d1.shape, np.inf)
            take = (obs < 0) & (d1 < gate) & (d2 > 2 * d1)
            claims = np.zeros((n, B), dtype=int)
            np.add.at(claims, (np.nonzero(take)[0], best[take]), 1)
            take &= claims[np.arange(n)[:, None], best] == 1
            obs_blob[idx, c] = np.where(take, best, obs)
        return obs_blob


def _markers3d_arrays(rec):
    df = rec.markers3d
    t_all = df["t"].to_numpy(dtype=float)
    frame, t = group_times(t_all, rec.rig.optical_rate_hz)
    M = len(rec.rig.paddle.markers)
    marker = df["marker"].to_numpy()
    source = (rec.path / rec.session.get("files", {}).get("markers3d", "markers3d.csv")) if rec.path else "markers3d.csv"
    bad = (marker < 0) | (marker >= M) | (marker != np.round(marker))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"marker index {marker[i]!r} is not one of the {M} paddle markers", file=source, row=i + 1,
                         field="marker")
    X = np.full((len(t), M, 3), np.nan)
    X[frame, marker.astype(int)] = df[["x", "y", "z"]].to_numpy(dtype=float)
    return t, X


def optical_observations(rec, tracker: OpticalTracker | None = None, progress=None) -> OpticalObservations:
    """Optical observations of a recording, from whichever optical stream it has.

    Parameters
    ----------
    rec : Recording
    tracker : OpticalTracker, optional
        Settings for markers.csv input.
    progress : callable, optional
        ``progress(done, total)``; called once, at the end.

    Returns
    -------
    OpticalObservations

    Raises
    ------
    InputError
        No optical stream, bad camera parameters, unknown cameras, degenerate marker geometry.
    """
    kind = rec.optical_kind
    rig = rec.rig
    src = rec.path / "session.json" if rec.path else None
    if kind is None:
        raise InputError("recording has no optical stream (markers.csv, markers3d.csv or poses.csv)", file=rec.path)
    if kind == "poses":
        df = rec.poses
        t = df["t"].to_numpy(dtype=float)
        p = df[["px", "py", "pz"]].to_numpy(dtype=float)
        q = quat.normalize(df[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float))
        ok = np.isfinite(p).all(1) & np.isfinite(q).all(1)
        M = len(rig.paddle.markers)
        m3 = quat.rotate(q[:, None], rig.paddle.markers) + p[:, None] if M else np.zeros((len(t), 0, 3))
        obs = OpticalObservations(t, p, q, ok, m3, source="poses", info={"frames": len(t), "frames_with_pose": int(ok.sum())})
    elif kind == "markers3d":
        rig.paddle.check_geometry(src)
        t, X = _markers3d_arrays(rec)
        p, q, ok, rms = pose_from_markers(rig.paddle.markers, X)
        obs = OpticalObservations(t, p, q, ok, X, source="markers3d",
                                  info={"frames": len(t), "frames_with_pose": int(ok.sum()),
                                        "marker_fit_rms_m": float(np.nanmedian(rms)) if ok.any() else None})
    else:
        if len(rig.cameras) < 2:
            raise InputError(f"markers.csv needs at least two cameras, session.json defines {len(rig.cameras)}",
                             file=src, field="cameras")
        rig.paddle.check_geometry(src)
        t, uv, seen, camera_t = blob_table(rec, camera_times=True)
        tracker = tracker or OpticalTracker()
        ambiguous = layout_ambiguity(rig.paddle.markers)["relabelling_rms_m"] < tracker.sigma_distance
        up = rest_up_direction(rec, t) if ambiguous else None
        obs = tracker.track(rig, t, uv, up_body=up, camera_t=camera_t, symmetric=ambiguous)
        if up is not None:                  # how many frames had an up direction to tell the labellings apart
            obs.info["rest_up_frames"] = int(np.isfinite(up).all(1).sum())
        # staggered triggers show here (see the module docstring)
        obs.camera_t = camera_t
        obs.info["mean_cameras_per_frame"] = float(seen.sum(1).mean()) if len(t) else 0.0
        obs.info["max_camera_time_offset_s"] = float(np.nanmax(np.abs(camera_t - t[:, None]), initial=0.0))
        off = np.nanmedian(np.where(seen, camera_t - camera_t[:, :1], np.nan), axis=0) if len(t) else np.zeros(0)
        obs.info["camera_time_offsets_s"] = {n: (float(o) if np.isfinite(o) else None)
                                             for n, o in zip(rig.camera_names, off)}
    if progress is not None:
        progress(1, 1)
    return obs

