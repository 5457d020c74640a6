"""The filter's epoch loop as one compiled kernel (numba, ``cache=True``), with a Python way out.

:func:`run_epochs` runs intervals ``j0 … j1-1`` of :meth:`mocap.fusion.ErrorStateKF.run` —
propagate, update at optical epochs (the model's compiled update of
:mod:`mocap.fusion._model_kernels`), RTS gain, store — without returning to Python. It stops early
at an interval it leaves to the Python path, after propagating it (the prior is in the ``Pp``
buffer, ``Φ P`` in ``PhiP``):

- exit 1: the epoch's update needs Python (a covariance not positive definite, a rotation near π,
  or the frame that completes ``recover_after`` rejected frames and so reopens the covariance and
  restarts the pose);
- exit 2: the update is done (posterior in ``P``) but the prior is not numerically positive
  definite, so the RTS gain needs the least-squares fallback.

numba's cache of the kernel holds the kernels it calls (:mod:`mocap.fusion._kernels`,
:mod:`mocap.fusion._model_kernels`) compiled in, and is checked against this file's time stamp
only: a change to them comes with a change here (this line, last for one loop over every model
kind, the model updates inlined, the gated update's int64 block size), or a warm cache keeps running
the old code.
"""
from __future__ import annotations

import time

import numpy as np
from numba import njit

from ._kernels import correct, gated_update, note_compile, propagate, rts_gain_into, take_compile_seconds  # noqa: F401
from ._model_kernels import KINDS, placeholder, update_markers, update_pixels, update_pose

EXIT_DONE, EXIT_UPDATE, EXIT_GAIN = 0, 1, 2


@njit(cache=True)
def _store(k, p, v, R, bg, ba, P, trace):
    """Epoch ``k``'s posterior into the trace arrays (as ``_Trace.store``)."""
    tp, tv, tR, tbg, tba, P_diag, P_pose = trace
    for r in range(3):
        tp[k, r], tv[k, r], tbg[k, r], tba[k, r] = p[r], v[r], bg[r], ba[r]
        for c in range(3):
            tR[k, r, c] = R[r, c]
    for r in range(P.shape[0]):
        P_diag[k, r] = P[r, r]
    if k < P_pose.shape[0]:         # (0, 6, 6) unless ErrorStateKF.pose_covariance
        for r in range(6):
            for c in range(6):
                P_pose[k, r, c] = P[r, c]


@njit(cache=True)
def no_update(model, frame, p, R, P_prior, gate, P_out, dx):
    """The compiled loop's update without a measurement model: nothing to update with."""
    return 2, 0.0, 0, 0, 0, 0


UPDATES = (no_update, update_pixels, update_markers, update_pose)
"""The compiled loop's model updates, by the kind number :func:`run_epochs` passes it (its ``models``
tuple holds one array tuple per kind, in this order after the first: the order of
:data:`mocap.fusion._model_kernels.KINDS`)."""
_PLACEHOLDERS = tuple(placeholder(kind) for kind in KINDS)


@njit(cache=True)
def _run_epochs(j0, j1, kind, models, epoch_frame, t_epochs, prop, offset, state, bufs, trace, records, ctrl):
    """Intervals ``j0 … j1-1`` of the filter loop with the model update ``UPDATES[kind]``; returns
    ``(j, exit)`` (``j = j1``, exit 0 when done).

    One kernel for every measurement model (compiled once: the kind is a run-time switch, the
    ``models`` tuple ``(pixels, markers, poses)`` always of the same types, the unused kinds' arrays
    empty): numba compiled a loop per model kind when the update was chosen by type (34 s of the
    fusion's 82 s cold compile for three copies of the same loop).

    ``prop``: the :class:`mocap.fusion.Propagation` arrays of intervals ``offset …`` (a chunk);
    ``state``: ``(p, v, R, bg, ba)`` (in place); ``bufs``: ``(P, Pp, PhiP, Phi)`` (posterior, prior, ``Φ P``, transition); ``trace``: the
    stored ``(p, v, R, bg, ba, P_diag, P_pose)``; ``records``: ``(dx, gain, nis, dof, n_obs,
    n_gated)``; ``ctrl`` float64 ``[t_last_update, rejected_run, recover_after, gap_ungated_s,
    gate, associated]`` (the first two and the count of pixels labelled by the model updated in place).
    """
    dt, dR, dv, dp, J_Rg, pv, jb, dcov, q_bg, q_ba, g_dt, g_dt2, bg_lin, ba_lin = prop
    p, v, R, bg, ba = state
    P, Pp, PhiP, Phi = bufs
    dx, gain, nis, dof, n_obs, n_gated = records
    pixels, markers, poses = models
    n = P.shape[0]
    dx_k = np.zeros(n)
    for j in range(j0, j1):
        propagate(j - offset, dt[j - offset], dR, dv, dp, J_Rg, pv, jb, dcov, q_bg, q_ba, g_dt, g_dt2, bg_lin, ba_lin,
                  p, v, R, bg, ba, P, Phi, PhiP, Pp, j % 16 == 0)
        k = j + 1
        frame = epoch_frame[k]
        accepted = False
        if frame >= 0 and kind > 0:
            gate = ctrl[4]
            if ctrl[3] > 0 and t_epochs[k] - ctrl[0] > ctrl[3]:
                gate = np.inf
            if kind == 1:
                status, nis_k, dof_k, n_obs_k, n_gated_k, assoc_k = update_pixels(pixels, frame, p, R, Pp, gate, P,
                                                                                  dx_k)
            elif kind == 2:
                status, nis_k, dof_k, n_obs_k, n_gated_k, assoc_k = update_markers(markers, frame, p, R, Pp, gate, P,
                                                                                   dx_k)
            else:
                status, nis_k, dof_k, n_obs_k, n_gated_k, assoc_k = update_pose(poses, frame, p, R, Pp, gate, P, dx_k)
            if status < 0 or (status == 0 and ctrl[1] + 1 >= ctrl[2]):
                return j, EXIT_UPDATE
            ctrl[5] += assoc_k
            if status <= 1:
                n_obs[k], n_gated[k] = n_obs_k, n_gated_k
            if status == 1:
                accepted = True
                ctrl[1] = 0.0
                ctrl[0] = t_epochs[k]
                nis[k], dof[k] = nis_k, dof_k
                dx[k] = dx_k
                correct(p, v, R, bg, ba, dx_k)
            elif status == 0:
                ctrl[1] += 1.0
        if not accepted:
            P[:, :] = Pp
        if j < len(gain) and not rts_gain_into(Pp, PhiP, gain[j]):
            return j, EXIT_GAIN
        _store(k, p, v, R, bg, ba, P, trace)
    return j1, EXIT_DONE


def run_epochs(j0, j1, update, model, epoch_frame, t_epochs, prop, offset, state, bufs, trace, records, ctrl):
    """Intervals ``j0 … j1-1`` of the filter loop (see :func:`_run_epochs`) with the model update
    ``update`` (one of :data:`UPDATES`) and its array tuple ``model`` (the model's ``kernel()``; the
    other kinds get their empty :func:`mocap.fusion._model_kernels.placeholder`); the time spent
    compiling the kernel (or loading it from numba's cache) is noted."""
    if update not in UPDATES:
        raise ValueError("the compiled loop does not know this model update")
    kind = UPDATES.index(update)
    models = list(_PLACEHOLDERS)
    if kind > 0:
        models[kind - 1] = model
    before, wall = len(_run_epochs.overloads), time.perf_counter()
    out = _run_epochs(j0, j1, kind, tuple(models), epoch_frame, t_epochs, prop, offset, state, bufs, trace, records,
                      ctrl)
    if len(_run_epochs.overloads) > before:
        note_compile(time.perf_counter() - wall)
    return out


def compiled_loop_signatures() -> dict:
    """How many signatures the compiled epoch loop and its gated update hold in this process: the
    loop one once any model has run (compiled or loaded from numba's cache), whatever the models (a
    second one would be a model's ``kernel()`` arrays of other types than its placeholder: a second
    compile of the loop costs ~10 s); the update one if compiled here, none if the loop came from
    the cache (its callees are compiled into it) and the Python path did not need it."""
    return {"epoch_loop": len(_run_epochs.overloads), "gated_update": len(gated_update.overloads)}
