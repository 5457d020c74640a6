"""Lagrangian network: equilibrium = weighted least-norm solution, dynamics, warm start."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from sklearn.base import clone

from playback.robot import LagrangianNetwork, weighted_least_norm


def _problem(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(6, 7))
    xdot = rng.normal(size=6)
    w = 1.0 + rng.uniform(0, 50, size=7)
    return J, xdot, w


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_equilibrium_is_weighted_least_norm(seed):
    J, xdot, w = _problem(seed)
    net = LagrangianNetwork()
    u = net.solve(J, xdot, w)
    W = np.diag(w)
    closed = np.linalg.inv(W) @ J.T @ np.linalg.solve(J @ np.linalg.inv(W) @ J.T, xdot)
    assert np.abs(u - closed).max() <= 1e-8 * max(1.0, np.abs(closed).max())
    assert np.allclose(weighted_least_norm(J, xdot, w), closed, atol=1e-10)
    assert np.allclose(weighted_least_norm(J, xdot, W), closed, atol=1e-10)
    # equilibrium of the ODE: both right-hand sides vanish (the multipliers v to a looser tolerance)
    du, dv = net.derivative(J, xdot, w, net.u_, net.v_)
    assert np.abs(dv).max() * net.epsilon < 1e-9
    assert np.abs(du).max() * net.epsilon / w.max() < 1e-6


def test_signs_the_ode_converges_from_rest():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(6, 7))
    xdot = rng.normal(size=6)
    w = 1.0 + rng.uniform(0, 2, size=7)
    net = LagrangianNetwork(epsilon=1.0, step=0.5)
    t, u, v = net.simulate(J, xdot, w, duration=1500.0)
    target = weighted_least_norm(J, xdot, w)
    err = np.abs(u - target).max(axis=1)
    assert err[-1] < 1e-6 and err[-1] < 1e-4 * err[0]
    # the system matrix [[-W, -Jᵀ], [J, 0]] is Hurwitz; with the v-equation's sign flipped it is not
    A = np.block([[-np.diag(w), -J.T], [J, np.zeros((6, 6))]])
    flipped = np.block([[-np.diag(w), -J.T], [-J, np.zeros((6, 6))]])
    assert np.linalg.eigvals(A).real.max() < 0
    assert np.linalg.eigvals(flipped).real.max() > 0


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the divergence it shows
def test_explicit_euler_needs_small_steps():
    J, xdot, w = _problem(2)
    target = weighted_least_norm(J, xdot, w)
    big = LagrangianNetwork(epsilon=1e-6, step=1e-4, method="euler", max_iter=200)
    u = big.solve(J, xdot, w)
    assert not np.all(np.isfinite(u)) or np.abs(u - target).max() > 1.0   # unstable
    implicit = LagrangianNetwork(epsilon=1e-6, step=1e-4)                  # same h/ε = 100
    assert np.abs(implicit.solve(J, xdot, w) - target).max() < 1e-8


def test_warm_start_takes_fewer_steps():
    J, xdot, w = _problem(3)
    net = LagrangianNetwork(epsilon=1e-6, step=1e-3)
    net.solve(J, xdot, w)
    cold = net.n_iter_
    net.solve(J + 1e-4, xdot * 1.001, w)
    assert net.n_iter_ < cold
    net.reset()
    net.solve(J + 1e-4, xdot * 1.001, w)
    assert net.n_iter_ >= cold - 1


def test_parameters_are_scikit_learn_s():
    net = LagrangianNetwork(epsilon=2e-6, method="euler", max_iter=50)
    assert net.get_params() == {"epsilon": 2e-6, "step": 0.1, "method": "euler", "atol": 1e-12, "rtol": 1e-10,
                                "max_iter": 50, "warm_start": True, "settle": True}
    twin = clone(net)
    assert twin is not net and twin.get_params() == net.get_params()
    assert net.set_params(max_iter=7).max_iter == 7
