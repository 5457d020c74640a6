"""The compiled control loop's glue: the state of an :class:`~playback.robot.IKController` (weighting
terms, body witness points, network neurons) handed to :func:`~playback.robot._kernels.control_loop`
and back, so :meth:`~playback.robot.IKController.track` runs its steps in one numba call and only
the rare ones (a pybullet body query where the compiled distances cannot answer, a rotation error
beyond 3 rad, a non-finite solve, …) in Python.
"""
from __future__ import annotations

import numpy as np

from ._loop_kernel import (FS_CRITERION, FS_DISTANCE, FS_D_QUERY, FS_PEAK, FS_RATIO, IS_CALLS, IS_COMPILED, IS_ITERS,
                           IS_LIMITED, IS_MAX_ITER, IS_MODE, IS_N_ITER, IS_QUERIES, IS_SETTLE, IS_SETTLED, IS_SNS,
                           IS_SOLVER, IS_WARM, IS_WITNESS, control_loop, control_work)
from ._distance import gjk_scratch

_MODES = {"identity": 0, "limits": 1, "full": 2}


def _no_shapes() -> tuple:
    """Stand-in :attr:`~playback.robot.Arm.shape_arrays` (one empty shape each) for an arm without them."""
    i, f = np.zeros(1, dtype=np.int64), np.zeros(1)
    return (i, i, np.zeros(2, dtype=np.int64), np.zeros((1, 3)), f, np.zeros((1, 3)), f, i,
            np.zeros(2, dtype=np.int64), np.zeros((1, 3)), f, np.zeros((1, 3)), f, np.zeros((2, 3)), *gjk_scratch(),
            np.zeros(2, dtype=np.int64), i, np.zeros((0, 3)), np.zeros(2, dtype=np.int64), i, np.zeros((0, 3)))


class CompiledLoop:
    """Runs steps of ``controller``'s loop in :func:`~playback.robot._kernels.control_loop`.

    Parameters
    ----------
    controller : IKController
        With the closed form or the network solver, implicit method (see :meth:`supports`).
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
        L = len(arm.arm_link_indices)
        # the loop's state and scratch arrays, made once per controller (a track makes one loop per
        # snapshot, the loops of a controller never overlap); the state is set before each use
        scratch = getattr(c, "_loop_scratch", None)
        if scratch is None or len(scratch[3][1]) != L:
            # body witness points (q_query, k, local, N, body, d, P): committed and a fresh query's
            scratch = c._loop_scratch = (np.zeros(5), np.zeros(14, dtype=np.int64), control_work(), *(
                (np.zeros(7), np.zeros(L, dtype=np.int64), np.zeros((L, 3)), np.zeros((L, 3)), np.zeros((L, 3)),
                 np.zeros(L), np.zeros((L, 3))) for _ in range(2)), np.zeros(7))
        self.fs, self.ist, self.work, self.wit, self.fresh, self._zeros = scratch
        self.fs[:] = 0.0
        self.ist[:] = 0
        self.closed = c.solver == "closed"
        self.ist[[IS_MODE, IS_MAX_ITER, IS_WARM, IS_SETTLE, IS_COMPILED, IS_SOLVER, IS_SNS]] = (
            self.mode, net.max_iter, net.warm_start, net.settle,
            body.distances == "compiled" and arm.shape_arrays is not None, self.closed, c.velocity_limiting == "sns")
        # pybullet-only arms pass shapes that are never queried (IS_COMPILED 0)
        self._shapes = arm.shape_arrays if arm.shape_arrays is not None else _no_shapes()

    @staticmethod
    def supports(controller) -> bool:
        """The loop runs the closed form and the network with the implicit method."""
        return controller.solver == "closed" or controller.network.method == "implicit"

    def ready(self) -> bool:
        """The controller's state is one the compiled loop continues (after the first step)."""
        c = self.c
        net = c.network
        if not self.closed and net.warm_start and (getattr(net, "u_", None) is None or net.u_.shape != (7,) or net.v_.shape != (6,)):
            return False
        if self.mode == 0:
            return True
        if c.weighting.limits.previous_ is None:
            return False
        body = c.weighting.body
        return self.mode == 1 or (body.previous_ is not None and body._q_query is not None)

    def run(self, i: int, q: np.ndarray, out, peak: float, iters: int, limited: int):
        """Steps i, … from joints ``q`` (7,) until the end or a step left to Python.

        ``out`` = (q_cmd, qd_cmd, p, R, body_distance) arrays of the track, filled in from row i.
        Returns ``(j, q, peak, iters, limited)``: the first step not done (``len`` when all are done),
        the joints there, the peak velocity ratio, the sum of network iterations and the number of
        velocity-limited steps so far.
        """
        c = self.c
        arm, lim, body, net = c.arm, c.weighting.limits, c.weighting.body, c.network
        fs, ist = self.fs, self.ist
        full = self.mode == 2
        fs[FS_D_QUERY], fs[FS_DISTANCE], fs[FS_PEAK] = body._d_query, body.distance_, peak
        ist[IS_CALLS], ist[IS_QUERIES], ist[IS_ITERS], ist[IS_LIMITED] = body.calls_, body.queries_, iters, limited
        if full:
            self._load_witness(body)
        warm = net.warm_start and not self.closed
        q = np.array(q, dtype=float)
        j = control_loop(i, q, *self.targets, arm._H, arm._axes, arm._tip_h, lim.lower, lim.upper, c._lo, c._hi,
                           c._inv_vmax, arm.velocity_limits, self.fp, fs, ist,
                           lim.previous_ if self.mode else self._zeros, body.previous_ if full else self._zeros,
                           self.wit, self.fresh, self._shapes,
                           net.u_ if warm else np.zeros(7), net.v_ if warm else np.zeros(6), *c._clamp_state, self.work,
                           *out)
        if j > i:
            if full:
                self._store_witness(body)
            if not self.closed:
                self._store_network(net, warm)
            c.last_ratio_ = float(fs[FS_RATIO])
        return j, q, float(fs[FS_PEAK]), int(ist[IS_ITERS]), int(ist[IS_LIMITED])

    def _store_network(self, net, warm: bool) -> None:
        """The network's last step into its attributes (the neurons are updated in place if ``warm``)."""
        net.n_iter_, net.settled_ = int(self.ist[IS_N_ITER]), bool(self.ist[IS_SETTLED])
        if not warm:           # the network's state is that of the last step (the arrays passed)
            net.u_, net.v_ = self.work[12].copy(), self.work[13].copy()
        J, w = self.work[5], self.work[6]
        net._last = (J.copy(), self.work[11].copy(), w.copy(), None)

    def _load_witness(self, body) -> None:
        """The body weighting's last query into the loop's witness arrays."""
        self.wit[0][:] = body._q_query
        C = 0 if body._witness is None else len(body._witness[0])
        self.ist[IS_WITNESS] = C
        if C:
            for a, b in zip(self.wit[1:], body._witness):
                a[:C] = b

    def _store_witness(self, body) -> None:
        """The loop's state back into the body weighting (a new query: its witness points)."""
        fs, ist = self.fs, self.ist
        body.distance_, body.criterion_ = float(fs[FS_DISTANCE]), float(fs[FS_CRITERION])
        body.calls_ = int(ist[IS_CALLS])
        if ist[IS_QUERIES] != body.queries_:
            body.queries_ = int(ist[IS_QUERIES])
            body._q_query = self.wit[0].copy()
            body._d_query = float(fs[FS_D_QUERY])
            C = int(ist[IS_WITNESS])
            body._witness = tuple(a[:C].copy() for a in self.wit[1:]) if C else None
