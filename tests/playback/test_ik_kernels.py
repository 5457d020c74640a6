"""The compiled IK kernels against the numpy code they replaced (reference copies kept here only)."""
import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st
from scipy.linalg.lapack import dgetrf, dgetri

from mocap.base.rotations import cross, log_matrix
from playback.robot import BodyCollisionWeighting, IKController, LagrangianNetwork, weighted_least_norm


def _old_kinematics(arm, q):
    """The numpy chain before the kernels: prefix scan of the joint transforms, then the Jacobian."""
    H = arm._H
    M = H[0] + np.sin(q)[:, None, None] * H[1] + (1.0 - np.cos(q))[:, None, None] * H[2]
    M[1:] = M[:-1] @ M[1:]
    M[2:] = M[:-2] @ M[2:]
    M[4:] = M[:-4] @ M[4:]
    axes = np.einsum("nij,nj->ni", M[:, :3, :3], arm._axes)
    T = M[6] @ arm._tip_h
    origins, p = M[:, :3, 3], T[:3, 3]
    J = np.vstack([cross(axes, p - origins).T, axes.T])
    return p, T[:3, :3], J, origins, axes, M


def _old_network(J, xdot, w, u, v, r=1e5, atol=1e-12, rtol=1e-10, max_iter=100_000):
    """The backward-Euler network by step doubling of the explicitly inverted map (the old solve)."""
    m, n = J.shape
    N = n + m
    M = np.zeros((N + 1, N + 1))
    M[n:N, n:N] = np.eye(m)
    M[N, N] = 1.0
    M[np.arange(n), np.arange(n)] = 1.0 + r * w
    M[:n, n:N] = r * J.T
    M[n:N, :n] = -r * J
    M[n:N, N] = r * xdot
    lu, piv, _ = dgetrf(M)
    T, _ = dgetri(lu, piv)
    z = np.concatenate([u, v, [1.0]])
    tol = atol + rtol * np.abs(xdot).max()
    utol = atol + rtol * max(np.abs(u).max(), 1e-300)
    k, steps = 0, 1
    while k < max_iter:
        z_new = T @ z
        k += steps
        du = np.abs(z_new[:n] - z[:n]).max()
        z = z_new
        if du <= utol and np.abs(J @ z[:n] - xdot).max() <= tol:
            break
        T = T @ T
        steps *= 2
    return z[:n], z[n:N]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-2.5, 2.5), min_size=7, max_size=7))
def test_one_pass_kinematics_equal_the_numpy_chain(arm, q):
    q = np.array(q)
    new = arm.kinematics(q)
    old = _old_kinematics(arm, q)
    for a, b in zip(new, old):
        assert np.abs(a - b).max() <= 1e-14
    assert np.abs(arm.last_transforms_ - old[5]).max() <= 1e-14
    again = arm.kinematics(q, reuse=True)
    assert all(np.array_equal(a, b) for a, b in zip(new, again))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(1.0, 1e4), st.booleans())
@example(1076, 170.0, False)
def test_network_equals_the_step_doubling_network(seed, spread, warm):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(6, 7))
    xdot = rng.normal(size=6)
    w = np.exp(rng.uniform(0.0, np.log(spread), size=7))
    u0 = rng.normal(size=7) if warm else np.zeros(7)
    v0 = rng.normal(size=6) if warm else np.zeros(6)
    u_old, _ = _old_network(J, xdot, w, u0, v0)
    net = LagrangianNetwork()
    net.u_, net.v_ = u0.copy(), v0.copy()
    u = net.solve(J, xdot, w)
    scale = max(1.0, np.abs(u_old).max())
    assert np.abs(u - u_old).max() <= 1e-8 * scale
    # the stopping rule's residual, or (ill-conditioned J: seed 1076, spread 170, cond 829 hit 1.5e-10)
    # within 2x of the round-off floor: the residual of the closed-form equilibrium in floats
    u_eq = (J / w).T @ np.linalg.solve((J / w) @ J.T, xdot)
    floor = np.abs(J @ u_eq - xdot).max()
    assert np.abs(J @ u - xdot).max() <= max(1e-12 + 1e-10 * np.abs(xdot).max() + 1e-12 * scale, 2.0 * floor)
    assert net.n_iter_ <= net.max_iter


def test_unsettled_network_takes_its_equilibrium():
    rng = np.random.default_rng(3)
    J, xdot, w = rng.normal(size=(6, 7)), rng.normal(size=6), 1.0 + rng.uniform(0, 1e4, size=7)
    net = LagrangianNetwork(max_iter=1, atol=0.0, rtol=0.0)
    u = net.solve(J, xdot, w)
    assert net.n_iter_ == 1 and not net.settled_
    exact = (J.T / w[:, None]) @ np.linalg.solve((J / w) @ J.T, xdot)
    assert np.abs(u - exact).max() <= 1e-10 * max(1.0, np.abs(exact).max())
    raw = LagrangianNetwork(max_iter=1, atol=0.0, rtol=0.0, settle=False)
    assert np.abs(raw.solve(J, xdot, w) - exact).max() > 0.0   # one step from rest is not there yet


class _FakeArm:
    """Contacts given by the test: link i is moved by the first k_i joints, at the identity frames."""

    def __init__(self, contacts, k):
        self.contacts, self.k = contacts, k

    def body_contacts(self, q, max_distance):
        return self.contacts

    def moved_by(self, link):
        return self.k[link]

    def link_transforms(self, q):
        return np.tile(np.eye(4), (7, 1, 1))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_body_gradient_equals_the_einsum(seed):
    rng = np.random.default_rng(seed)
    C = int(rng.integers(1, 6))
    origins, axes = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    P, N = rng.normal(size=(C, 3)), rng.normal(size=(C, 3))
    d = rng.uniform(-0.01, 0.2, size=C)
    k = rng.integers(1, 8, size=C).astype(np.int64)
    influence, contact = 0.15, 0.005
    arm = _FakeArm([(d[c], c, P[c], N[c]) for c in range(C)], {c: int(k[c]) for c in range(C)})
    body = BodyCollisionWeighting(arm, influence=influence, contact=contact, tolerance=0.0, distances="pybullet")
    grad = body.gradient(np.zeros(7), origins, axes)
    near = d < influence
    d, k, P, N = d[near], k[near], P[near], N[near]
    de = np.maximum(d, contact)
    excess = 1.0 / de - 1.0 / influence
    coef = -2.0 * excess / (de * de)
    g = np.einsum("cjk,ck->cj", cross(axes[None], P[:, None, :] - origins[None]), N)
    g[np.arange(7)[None, :] >= k[:, None]] = 0.0
    assert np.allclose(grad, coef @ g, rtol=1e-12, atol=1e-9)
    assert body.criterion_ == pytest.approx(float(excess @ excess + coef @ (d - de)), rel=1e-12, abs=1e-12)


def test_task_command_equals_the_log_map(arm):
    """The compiled task command inside the step: with W = I, the closed form, no limit in reach,
    the step's velocity is the least-norm solution of ẋ_ff + K [p_des − p; log(R_des Rᵀ)]."""
    rng = np.random.default_rng(5)
    ctl = IKController(arm, "identity", solver="closed")
    q = np.array([0.6, -0.1, 0.6, 1.6, 0.0, 0.0, 0.0])
    p, R = arm.fk_matrix(q)
    J = arm.jacobian(q)
    for _ in range(20):
        p_des, R_des = arm.fk_matrix(q + rng.uniform(-2e-4, 2e-4, 7))
        ff = 1e-3 * rng.normal(size=6)
        step = ctl.step(q, p_des, R_des, ff, 0.005)
        xdot = ff + ctl.gain / 0.005 * np.concatenate([p_des - p, log_matrix(R_des @ R.T)])
        assert np.abs(step.u - weighted_least_norm(J, xdot, np.ones(7))).max() <= 1e-9


def test_control_loop_matches_the_closed_form(arm):
    """The whole step (kinematics, weighting, network) tracks as the closed-form step does."""
    from mocap.base import Trajectory
    t = np.arange(200) * 0.005
    q_path = np.array([0.6, -0.1, 0.6, 1.6, 0.0, 0.0, 0.0]) + 0.2 * np.sin(2 * np.pi * t)[:, None] * np.array(
        [1, 0.5, -0.5, 0.3, 0.5, -0.5, 0.2])
    poses = [arm.fk(q) for q in q_path]
    p = np.array([a for a, _ in poses])
    quats = np.array([b for _, b in poses])
    target = Trajectory(t, p, quats, np.zeros_like(p), np.zeros_like(p))
    net = IKController(arm, "full", solver="network").track(target)
    closed = IKController(arm, "full", solver="closed").track(target)
    assert np.abs(net.q - closed.q).max() <= 1e-9
    assert np.linalg.norm(net.p - target.p, axis=1).max() <= 5e-5


def _python_track(ctl, target):
    """The loop of :meth:`IKController.track` before the compiled loop: one ``step`` call per sample."""
    from mocap.base import rotations as quat
    n, dt = len(target), float(target.t[1] - target.t[0])
    R_des = quat.to_matrix(target.q)
    ff = np.zeros((n, 6))
    ff[:-1, :3] = np.diff(target.p, axis=0) / dt
    ff[:-1, 3:] = quat.log(quat.multiply(target.q[1:], quat.conjugate(target.q[:-1]))) / dt
    q = ctl.solve_pose(target.p[0], R_des[0])
    ctl.reset()
    Q, dist, iters = np.empty((n, 7)), np.full(n, np.nan), 0
    for i in range(n):
        q_next, _, _, _, _ = ctl.step(q, target.p[i], R_des[i], ff[i], dt)
        if ctl.weighting.mode == "full":
            dist[i] = ctl.weighting.body.distance_
        Q[i], q = q, q_next
        iters += getattr(ctl.network, "n_iter_", 0)
    return Q, dist, iters / n


@pytest.mark.parametrize("mode", ["full", "limits", "identity"])
@pytest.mark.parametrize("amplitude", [0.35, 0.6])
def test_compiled_loop_equals_the_python_steps(arm, near_body_stroke, mode, amplitude):
    """track() runs its common steps in one compiled call and the rest (pybullet queries, clamping,
    velocity limiting) in Python: the joints, body distances and network steps are those of calling
    step() at every sample, bit for bit, on strokes that come near the body (0.35 rad: to 3 mm) or
    into it and past the velocity limits (0.6 rad: clamping and velocity limiting on ~1/2 the steps)."""
    target = near_body_stroke(amplitude)
    ctl = IKController(arm, mode)
    res = ctl.track(target)
    Q, dist, iters = _python_track(IKController(arm, mode), target)
    assert np.array_equal(res.q, Q)
    assert np.array_equal(res.body_distance, dist, equal_nan=True)
    assert res.network_iterations == pytest.approx(iters, abs=0.0)
    assert (res.velocity_limited > 100) == (amplitude > 0.5)
    if mode == "full":
        assert np.nanmin(dist) < ctl.weighting.body.influence and ctl.weighting.body.queries_ > 1


def test_compiled_closed_form_equals_the_python_steps(arm, near_body_stroke):
    """The closed-form solver in the compiled loop (Cholesky) against the Python step (LU): the same
    joints to rounding."""
    target = near_body_stroke(0.35)
    res = IKController(arm, "full", solver="closed").track(target)
    Q, _, _ = _python_track(IKController(arm, "full", solver="closed"), target)
    assert np.abs(res.q - Q).max() <= 1e-10


class _NumpyLimiting(IKController):
    """The control step as it was in numpy before joint clamping and SNS were compiled (reference
    copy kept here only): every step in Python, the reduced problems by a second network."""

    def reset(self):
        super().reset()
        self._clamp_network = LagrangianNetwork(**self.network.get_params())

    def _clamp(self, u, J, xdot, w, u_lo, u_hi):
        over = (u > u_hi) | (u < u_lo)
        if not over.any():
            return u
        fixed, u_fix = np.zeros(7, dtype=bool), np.zeros(7)
        for _ in range(3):
            if not over.any() or np.count_nonzero(~(fixed | over)) < J.shape[0]:
                break
            u_fix[over] = np.minimum(np.maximum(u, u_lo), u_hi)[over]
            fixed |= over
            free = ~fixed
            rhs = xdot - J[:, fixed] @ u_fix[fixed]
            try:
                u_free = (self._clamp_network.solve(J[:, free], rhs, w[free]) if self.solver == "network"
                          else weighted_least_norm(J[:, free], rhs, w[free]))
            except np.linalg.LinAlgError:
                break
            if not np.isfinite(u_free).all():
                self._clamp_network.reset()
                break
            u = u_fix.copy()
            u[free] = u_free
            over = ((u > u_hi) | (u < u_lo)) & ~fixed
        return u

    def step(self, q, p_des, R_des, xdot_ff, dt):
        p, R, J, origins, axes = self.arm.kinematics(q)
        w = self.weighting(q, origins, axes, self.arm.last_transforms_)
        xdot = xdot_ff + self.gain / dt * np.concatenate([p_des - p, log_matrix(R_des @ R.T)])
        u = self.network.solve(J, xdot, w) if self.solver == "network" else weighted_least_norm(J, xdot, w)
        lo, hi, vmax = self._lo, self._hi, self.arm.velocity_limits
        self.last_ratio_ = r_after = float((np.abs(u) / vmax).max())
        if ((q + u * dt > hi) | (q + u * dt < lo)).any():
            u = self._clamp(u, J, xdot, w, (lo - q) / dt, (hi - q) / dt)
            r_after = float((np.abs(u) / vmax).max())
        limited = r_after > 1.0
        if limited and self.velocity_limiting == "sns":
            u_sns = self._clamp(u, J, xdot, w, np.maximum((lo - q) / dt, -vmax), np.minimum((hi - q) / dt, vmax))
            if (np.abs(u_sns) <= vmax * (1 + 1e-9)).all() and \
                    np.abs(J @ u_sns - xdot).max() <= 1e-6 * max(np.abs(xdot).max(), 1e-9):
                u, r_after = u_sns, 1.0
        if r_after > 1.0:
            u = u / r_after
        q_next = np.clip(q + u * dt, lo, hi)
        return q_next, (q_next - q) / dt, p.copy(), R.copy(), limited


@pytest.mark.parametrize("solver,limiting", [("network", "sns"), ("closed", "sns"), ("network", "scale")])
def test_compiled_limiting_equals_the_numpy_step(arm, near_body_stroke, solver, limiting):
    """Joint clamping and velocity limiting run in the compiled loop (no step of a stroke past the
    velocity limits and the last joint's position limits goes to Python after the first) and give the
    joints of the numpy step within 1e-9 rad (measured: 1e-12; the closed form by Cholesky against LU)."""
    target = near_body_stroke(0.6, wrist=2.5)
    ctl = IKController(arm, "limits", solver=solver, velocity_limiting=limiting)
    calls = []
    step = ctl.step
    ctl.step = lambda *a: calls.append(1) or step(*a)
    res = ctl.track(target)
    Q, _, _ = _python_track(_NumpyLimiting(arm, "limits", solver=solver, velocity_limiting=limiting), target)
    assert len(calls) == 1 and res.velocity_limited > 100
    assert np.isclose(np.abs(res.q[:, 6]), arm.upper[6] - ctl.limit_margin).sum() >= 20      # held at the limit
    assert np.abs(res.q - Q).max() <= 1e-9


@pytest.mark.parametrize("mode", ["full", "limits"])
def test_a_resumed_track_equals_the_whole_run(arm, near_body_stroke, mode):
    """A run stopped at sample r and resumed from its state along a trajectory that differs only
    after sample r (the feed-forward of step r − 1 reads sample r) gives the steps of the whole run
    along that trajectory, bit for bit (clamping, velocity limiting and body queries on the way)."""
    from mocap.base import Trajectory
    base, other = near_body_stroke(0.6, wrist=2.5), near_body_stroke(0.5, wrist=2.0)
    r = 150
    P, Q = base.p.copy(), base.q.copy()
    P[r + 1:], Q[r + 1:] = other.p[r + 1:], other.q[r + 1:]
    changed = Trajectory.from_poses(base.t, P, Q)
    ctl = IKController(arm, mode)
    whole = ctl.track(changed)
    head = ctl.track(base, stop=r)
    assert head.end.index == r and np.isnan(head.q[r:]).all() and np.array_equal(head.q[:r], whole.q[:r])
    ctl.track(other)                                 # the controller's state is the resumed run's own
    tail = ctl.track(changed, start=head.end)
    assert np.isnan(tail.q[:r]).all()
    for a, b in [(tail.q, whole.q), (tail.p, whole.p), (tail.qdot, whole.qdot), (tail.body_distance, whole.body_distance)]:
        assert np.array_equal(a[r:], b[r:], equal_nan=True)
    assert tail.velocity_limited > 50
