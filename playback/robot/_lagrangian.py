"""The Lagrangian network of Wang, Hu & Jiang (1999) for redundant-arm inverse kinematics.

Problem (one control step): minimise ½ q̇ᵀ W q̇ subject to J q̇ = ẋ, with ẋ = ẋ_d + K (x_d − x)
(the task-space command, 6-vector ``[v; ω]`` in the table frame) and W symmetric positive definite
(here diagonal, from :mod:`playback.robot._weighting`).  The Lagrangian is L = ½ uᵀWu + vᵀ(Ju − ẋ);
the network has joint-velocity neurons ``u`` (n) and Lagrange-multiplier neurons ``v`` (m):

    ε u̇ = −∂L/∂u = −W u − Jᵀ v
    ε v̇ = +∂L/∂v =  J u − ẋ

(gradient descent in u, ascent in v — the signs of the paper's saddle-point form).  At
equilibrium W u = −Jᵀ v and J u = ẋ, hence v* = −(J W⁻¹ Jᵀ)⁻¹ ẋ and
u* = W⁻¹ Jᵀ (J W⁻¹ Jᵀ)⁻¹ ẋ, the weighted least-norm solution.  With z = [u; v] the network is the
linear system ε ż = A z + b, A = [[−W, −Jᵀ], [J, 0]], b = [0; −ẋ]; for W ≻ 0 and J of full row
rank every eigenvalue of A has a negative real part, so z → z*.

Integration
-----------
ε is the network's time constant (s); the network is run for up to ``max_iter`` steps of length
``h`` (network time, s) per control step.  The default integrator is **implicit (backward) Euler**,
(I − (h/ε) A) z⁺ = z + (h/ε) b, which is A-stable: any h/ε is stable and large h/ε converges in a
few steps (explicit Euler needs h/ε below ~2/|λ_max(A)| and many thousand steps when J is poorly
conditioned).  J, W and ẋ are constant during a control step, so each implicit step solves the
same system; it is solved by the **Schur complement** of its diagonal block D = I + rW (r = h/ε):
S = I + r² J D⁻¹ Jᵀ (m × m, SPD, one Cholesky per control step), v⁺ = S⁻¹(v − rẋ + rJD⁻¹u),
u⁺ = D⁻¹(u − rJᵀv⁺) — no (n+m)² inverse, two m × m triangular solves per network step (compiled:
:func:`playback.robot._kernels.network_implicit`).
**Warm start**: the state (u, v) of the previous control step is the initial state.
**Stopping rule**: stop after the first step that changes u by at most ``atol`` + ``rtol`` ‖u₀‖∞
(u₀ the initial state) with the constraint residual ‖J u − ẋ‖∞ at most ``atol`` + ``rtol`` ‖ẋ‖∞.
**Bounded iteration count**: at most ``max_iter`` network steps (default 64; on the demo patterns
the network settles in 1–15 steps).  A network that has not settled by then (badly scaled W makes
some modes slow: 43 000 steps were seen on strokes that need the null space hard) is replaced by
its equilibrium, solved directly (v* = −(J W⁻¹ Jᵀ)⁻¹ ẋ, u* = −W⁻¹ Jᵀ v*, one Cholesky); ``settled_``
says which.  Either way the returned u is within the stopping rule's tolerance of the equilibrium
the unbounded network converges to, and meets the stopping rule's constraint residual unless
round-off forbids it: for an ill-conditioned J (cond ≈ 10³) the equilibrium solved directly in
floats already leaves ‖J u − ẋ‖∞ ≈ 10⁻¹⁰, and the network ends within 2× of that.
(The multipliers v converge too but are not needed to this precision.)  ``residual_`` reports
‖W u + Jᵀ v‖∞ / max(w) + ‖J u − ẋ‖∞.
Defaults: ε = 1 µs (an analog network's time constant), h = 0.1 s of network time, so r = h/ε = 10⁵.
"""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator

from ._kernels import network_equilibrium, network_implicit


def weighted_least_norm(J: np.ndarray, xdot: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Closed form u = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ẋ for diagonal W.

    Parameters
    ----------
    J : ndarray, shape (m, n)
        Jacobian (m ≤ n, full row rank).
    xdot : ndarray, shape (m,)
        Task-space velocity command.
    w : ndarray, shape (n,) or (n, n)
        Diagonal of W (positive), or the full SPD matrix.

    Returns
    -------
    ndarray, shape (n,)
        Joint velocities.
    """
    w = np.asarray(w, dtype=float)
    if w.ndim == 2:
        winv_jt = np.linalg.solve(w, J.T)
    else:
        winv_jt = J.T / w[:, None]
    return winv_jt @ np.linalg.solve(J @ winv_jt, xdot)


class LagrangianNetwork(BaseEstimator):
    """Recurrent Lagrangian network solving min ½uᵀWu s.t. Ju = ẋ (Wang, Hu & Jiang 1999).

    A scikit-learn ``BaseEstimator`` for its ``get_params`` / ``set_params`` / ``clone``; the
    parameters are never changed by :meth:`solve`.

    Parameters
    ----------
    epsilon : float
        Network time constant ε (s).
    step : float
        Network integration step h (s, network time); ``step / epsilon`` is the dimensionless step.
    method : {"implicit", "euler"}
        Backward Euler (default, A-stable) or explicit (forward) Euler, kept for comparison.
    atol, rtol : float
        Stopping rule on the KKT residual (see module docstring).
    max_iter : int
        Maximum network steps per :meth:`solve`.
    warm_start : bool
        Start each solve from the previous state (u, v).
    settle : bool
        Implicit method: a network not settled after ``max_iter`` steps is replaced by its
        equilibrium (module docstring); False returns the state after ``max_iter`` steps.

    Attributes
    ----------
    u_ : ndarray, shape (n,)
        Joint-velocity neurons after the last solve (rad/s).
    v_ : ndarray, shape (m,)
        Lagrange-multiplier neurons after the last solve.
    n_iter_ : int
        Network steps taken by the last solve.
    settled_ : bool
        The last solve met the stopping rule within ``max_iter`` steps (else, with ``settle``, its
        result is the equilibrium).
    residual_ : float
        KKT residual after the last solve.
    """

    def __init__(self, epsilon: float = 1e-6, step: float = 0.1, method: str = "implicit",
                 atol: float = 1e-12, rtol: float = 1e-10, max_iter: int = 64, warm_start: bool = True,
                 settle: bool = True):
        self.epsilon = epsilon
        self.step = step
        self.method = method
        self.atol = atol
        self.rtol = rtol
        self.max_iter = max_iter
        self.warm_start = warm_start
        self.settle = settle

    def reset(self) -> "LagrangianNetwork":
        """Forget the warm-start state."""
        for name in ("u_", "v_"):
            if hasattr(self, name):
                delattr(self, name)
        return self

    def derivative(self, J, xdot, w, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Right-hand side (u̇, v̇) of the network ODE for diagonal weights ``w`` (n,)."""
        return (-w * u - J.T @ v) / self.epsilon, (J @ u - xdot) / self.epsilon

    def _residual(self, J, xdot, w, u, v) -> float:
        """KKT residual ‖W u + Jᵀ v‖∞ / max(w) + ‖J u − ẋ‖∞ (scale-free in W)."""
        return float(np.abs(w * u + J.T @ v).max() / np.max(w) + np.abs(J @ u - xdot).max())

    def solve(self, J: np.ndarray, xdot: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Run the network to equilibrium for one control step.

        Parameters
        ----------
        J : ndarray, shape (m, n)
            Jacobian (table frame rows ``[v; ω]``).
        xdot : ndarray, shape (m,)
            Task-space command ``[v; ω]`` (m/s, rad/s).
        w : ndarray, shape (n,)
            Diagonal of the weighting matrix W (positive).

        Returns
        -------
        ndarray, shape (n,)
            Joint velocities u (rad/s), also stored as ``u_``.
        """
        J = np.asarray(J, dtype=float)
        xdot = np.asarray(xdot, dtype=float)
        w = np.asarray(w, dtype=float)
        m, n = J.shape
        if self.warm_start and getattr(self, "u_", None) is not None and self.u_.shape == (n,) \
                and self.v_.shape == (m,):
            u, v = self.u_.copy(), self.v_.copy()
        else:
            u, v = np.zeros(n), np.zeros(m)
        r = self.step / self.epsilon
        k = 0
        res = None
        settled = True
        if self.method == "implicit":
            k, settled = network_implicit(J, xdot, w, u, v, r, self.atol, self.rtol, self.max_iter)   # in place
            if k < 0 or (not settled and self.settle and not network_equilibrium(J, xdot, w, u, v)):
                raise np.linalg.LinAlgError("singular network matrix")
        elif self.method == "euler":
            tol = self.atol + self.rtol * float(np.abs(xdot).max())
            res = self._residual(J, xdot, w, u, v)
            while res > tol and k < self.max_iter:
                du, dv = self.derivative(J, xdot, w, u, v)
                u = u + self.step * du
                v = v + self.step * dv
                k += 1
                res = self._residual(J, xdot, w, u, v)
                if not np.isfinite(res):
                    break
            settled = res <= tol
        else:
            raise ValueError(f"unknown method {self.method!r}")
        self.u_, self.v_, self.n_iter_, self.settled_ = u, v, k, settled
        self._last = (J, xdot, w, res)
        return u

    @property
    def residual_(self) -> float:
        """KKT residual ‖W u + Jᵀ v‖∞ / max(w) + ‖J u − ẋ‖∞ after the last solve."""
        J, xdot, w, res = self._last
        return self._residual(J, xdot, w, self.u_, self.v_) if res is None else res

    def simulate(self, J, xdot, w, duration: float, u0=None, v0=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate the network for ``duration`` (s, network time) without a stopping rule.

        Returns times (K,), u (K, n) and v (K, m) — for plots and tests of the dynamics.
        """
        J = np.asarray(J, dtype=float)
        m, n = J.shape
        u = np.zeros(n) if u0 is None else np.array(u0, dtype=float)
        v = np.zeros(m) if v0 is None else np.array(v0, dtype=float)
        steps = int(np.ceil(duration / self.step))
        us, vs = [u], [v]
        saved = (self.max_iter, self.atol, self.rtol, self.warm_start, self.settle)
        self.max_iter, self.atol, self.rtol, self.warm_start, self.settle = 1, -1.0, 0.0, True, False
        try:
            self.u_, self.v_ = u, v
            for _ in range(steps):
                self.solve(J, xdot, w)
                us.append(self.u_)
                vs.append(self.v_)
        finally:
            self.max_iter, self.atol, self.rtol, self.warm_start, self.settle = saved
        return np.arange(steps + 1) * self.step, np.array(us), np.array(vs)
