"""The filter's epoch loop as one compiled kernel (numba, ``cache=True``), with a Python way out.

:func:`run_epochs` runs intervals ``j0 … j1-1`` of :meth:`mocap.fusion.ErrorStateKF.run` —
propagate, update at optical epochs (the model's compiled update of
:mod:`mocap.fusion._model_kernels`), RTS gain, store — without returning to Python. It stops early
at an interval it leaves to the Python path, after propagating it (the prior is in the ``Pp``
buffer, ``Φ P`` in ``PhiP``):

- exit 1: the epoch's update needs Python (raw blobs to label, a covariance not positive definite,
  a rotation near π, or the frame that completes ``recover_after`` rejected frames and so reopens
  the covariance and restarts the pose);
- exit 2: the update is done (posterior in ``P``) but the prior is not numerically positive
  definite, so the RTS gain needs the least-squares fallback.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ._kernels import correct, propagate, rts_gain_into

EXIT_DONE, EXIT_UPDATE, EXIT_GAIN = 0, 1, 2
_COMPILE_S = [0.0]


def note_compile(seconds: float) -> None:
    """Add ``seconds`` spent compiling (or loading from numba's cache) the loop's kernels."""
    _COMPILE_S[0] += seconds


def take_compile_seconds() -> float:
    """Seconds spent compiling kernels in this process since the last call (fusion.json ``compile``)."""
    seconds, _COMPILE_S[0] = _COMPILE_S[0], 0.0
    return seconds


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
    for r in range(6):
        for c in range(6):
            P_pose[k, r, c] = P[r, c]


@njit(cache=True)
def run_epochs(j0, j1, update, model, epoch_frame, t_epochs, prop, offset, state, bufs, trace, records, ctrl):
    """Intervals ``j0 … j1-1`` of the filter loop; returns ``(j, exit)`` (``j = j1``, exit 0 when done).

    ``prop``: the :class:`mocap.fusion.Propagation` arrays of intervals ``offset …`` (a chunk); ``state``: ``(p, v, R, bg, ba)`` (in
    place); ``bufs``: ``(P, Pp, PhiP, Phi)`` (posterior, prior, ``Φ P``, transition); ``trace``: the
    stored ``(p, v, R, bg, ba, P_diag, P_pose)``; ``records``: ``(dx, gain, nis, dof, n_obs,
    n_gated)``; ``ctrl`` float64 ``[t_last_update, rejected_run, recover_after, gap_ungated_s,
    gate]`` (the first two updated in place).
    """
    dt, dR, dv, dp, J_Rg, pv, jb, dcov, q_bg, q_ba, g_dt, g_dt2, bg_lin, ba_lin = prop
    p, v, R, bg, ba = state
    P, Pp, PhiP, Phi = bufs
    dx, gain, nis, dof, n_obs, n_gated = records
    n = P.shape[0]
    dx_k = np.zeros(n)
    for j in range(j0, j1):
        propagate(j - offset, dt[j - offset], dR, dv, dp, J_Rg, pv, jb, dcov, q_bg, q_ba, g_dt, g_dt2, bg_lin, ba_lin,
                  p, v, R, bg, ba, P, Phi, PhiP, Pp, j % 16 == 0)
        k = j + 1
        frame = epoch_frame[k]
        accepted = False
        if frame >= 0:
            gate = ctrl[4]
            if ctrl[3] > 0 and t_epochs[k] - ctrl[0] > ctrl[3]:
                gate = np.inf
            status, nis_k, dof_k, n_obs_k, n_gated_k = update(model, frame, p, R, Pp, gate, P, dx_k)
            if status < 0 or (status == 0 and ctrl[1] + 1 >= ctrl[2]):
                return j, EXIT_UPDATE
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
