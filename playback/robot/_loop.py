"""The compiled control loop's glue: the state of an :class:`~playback.robot.IKController` (weighting
terms, body witness points, network neurons) handed to :func:`~playback.robot._kernels.control_loop`
and back, so :meth:`~playback.robot.IKController.track` runs its common steps in one numba call and
only the rare ones (a pybullet body query, joint clamping, velocity limiting, …) in Python.
"""
from __future__ import annotations

import numpy as np

from . import _kernels as K

_MODES = {"identity": 0, "limits": 1, "full": 2}


class CompiledLoop:
    """Runs steps of ``controller``'s loop in :func:`~playback.robot._kernels.control_loop`.

    Parameters
    ----------
    controller : IKController
        With the network solver, implicit method (see :meth:`supports`).
    P_des : ndarray, shape (N, 3)
        Desired paddle positions (table frame, m).
    R_des : ndarray, shape (N, 3, 3)
        Desired paddle → table rotations.
    FF : ndarray, shape (N, 6)
        Task-velocity feed-forward ``[v; ω]`` (table frame; m/s, rad/s).
    dt : float
        Control period (s).
    """

    def __init__(self, controller, P_des, R_des, FF, dt: float):
        c = controller
        self.c = c
        arm, body, net = c.arm, c.weighting.body, c.network
        self.mode = _MODES[c.weighting.mode]
        self.targets = (np.ascontiguousarray(P_des, dtype=float), np.ascontiguousarray(R_des, dtype=float),
                        np.ascontiguousarray(FF, dtype=float))
        self.fp = np.array([dt, c.gain / dt, c.weighting.limits.max_term, body.gain, body.max_term, body.influence,
                            body.lever, body.tolerance, body.contact, body.influence + body.lookahead,
                            net.step / net.epsilon, net.atol, net.rtol])
        self.fs = np.zeros(5)
        self.ist = np.zeros(9, dtype=np.int64)
        self.ist[[K.IS_MODE, K.IS_MAX_ITER, K.IS_WARM, K.IS_SETTLE]] = (self.mode, net.max_iter, net.warm_start,
                                                                         net.settle)
        self.work = K.control_work()
        self._none = (np.zeros(1, dtype=np.int64), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)),
                      np.zeros(1), np.zeros((1, 3)))
        self._zeros = np.zeros(7)

    @staticmethod
    def supports(controller) -> bool:
        """The loop runs the network solver with the implicit method only."""
        return controller.solver == "network" and controller.network.method == "implicit"

    def ready(self) -> bool:
        """The controller's state is one the compiled loop continues (after the first step)."""
        c = self.c
        net = c.network
        if net.warm_start and (getattr(net, "u_", None) is None or net.u_.shape != (7,) or net.v_.shape != (6,)):
            return False
        if self.mode == 0:
            return True
        if c.weighting.limits.previous_ is None:
            return False
        body = c.weighting.body
        return self.mode == 1 or (body.previous_ is not None and body._q_query is not None)

    def run(self, i: int, q: np.ndarray, out, peak: float, iters: int):
        """Steps i, … from joints ``q`` (7,) until the end or a step left to Python.

        ``out`` = (q_cmd, qd_cmd, p, R, body_distance) arrays of the track, filled in from row i.
        Returns ``(j, q, peak, iters)``: the first step not done (``len`` when all are done), the joints
        there, the peak velocity ratio and the sum of network iterations so far.
        """
        c = self.c
        arm, lim, body, net = c.arm, c.weighting.limits, c.weighting.body, c.network
        fs, ist = self.fs, self.ist
        fs[K.FS_D_QUERY], fs[K.FS_DISTANCE], fs[K.FS_PEAK] = body._d_query, body.distance_, peak
        ist[K.IS_WITNESS] = body._witness is not None
        ist[K.IS_CALLS], ist[K.IS_ITERS] = body.calls_, iters
        witness = body._witness if body._witness is not None else self._none
        full = self.mode == 2
        warm = net.warm_start
        q = np.array(q, dtype=float)
        j = K.control_loop(i, q, *self.targets, arm._H, arm._axes, arm._tip_h, lim.lower, lim.upper, c._lo, c._hi,
                           c._inv_vmax, self.fp, fs, ist,
                           lim.previous_ if self.mode else self._zeros, body.previous_ if full else self._zeros,
                           body._q_query if full else self._zeros, *witness,
                           net.u_ if warm else np.zeros(7), net.v_ if warm else np.zeros(6), self.work, *out)
        if j > i:
            if full:
                body.distance_, body.criterion_, body.calls_ = float(fs[K.FS_DISTANCE]), float(fs[K.FS_CRITERION]), \
                    int(ist[K.IS_CALLS])
            net.n_iter_, net.settled_ = int(ist[K.IS_N_ITER]), bool(ist[K.IS_SETTLED])
            if not warm:       # the network's state is that of the last step (the arrays passed)
                net.u_, net.v_ = self.work[12].copy(), self.work[13].copy()
            J, w = self.work[5], self.work[6]
            net._last = (J.copy(), self.work[11].copy(), w.copy(), None)
            c.last_ratio_ = float(fs[K.FS_RATIO])
        return j, q, float(fs[K.FS_PEAK]), int(ist[K.IS_ITERS])
