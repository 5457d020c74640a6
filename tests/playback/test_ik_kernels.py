"""The compiled IK kernels against the numpy code they replaced (reference copies kept here only)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.linalg.lapack import dgetrf, dgetri

from mocap.base.rotations import cross, log_matrix
from playback.robot import Arm, IKController, LagrangianNetwork
from playback.robot._kernels import body_gradient, task_command


@pytest.fixture(scope="module")
def arm():
    a = Arm()
    yield a
    a.close()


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
    assert np.abs(J @ u - xdot).max() <= 1e-12 + 1e-10 * np.abs(xdot).max() + 1e-12 * scale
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
    grad = np.empty(7)
    crit = body_gradient(d, k, P, N, origins, axes, influence, contact, grad)
    near = d < influence
    d, k, P, N = d[near], k[near], P[near], N[near]
    de = np.maximum(d, contact)
    excess = 1.0 / de - 1.0 / influence
    coef = -2.0 * excess / (de * de)
    g = np.einsum("cjk,ck->cj", cross(axes[None], P[:, None, :] - origins[None]), N)
    g[np.arange(7)[None, :] >= k[:, None]] = 0.0
    assert np.allclose(grad, coef @ g, rtol=1e-12, atol=1e-9)
    assert crit == pytest.approx(float(excess @ excess + coef @ (d - de)), rel=1e-12, abs=1e-12)


def test_task_command_equals_the_log_map(arm):
    rng = np.random.default_rng(5)
    for _ in range(50):
        q1, q2 = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
        p, R = arm.fk_matrix(q1)
        p_des, R_des = arm.fk_matrix(q2)
        ff = rng.normal(size=6)
        out = np.empty(6)
        ok = task_command(ff, 160.0, p_des, p, R_des, R, out)
        ref = ff + 160.0 * np.concatenate([p_des - p, log_matrix(R_des @ R.T)])
        if ok:
            assert np.abs(out - ref).max() <= 1e-10
        else:
            assert np.linalg.norm(log_matrix(R_des @ R.T)) > 3.0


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
