"""Tests of edlfunnel.trajopt: SCvx on known problems."""

import numpy as np
import pytest
import sympy as sp

from edlfunnel.systems import System
from edlfunnel.trajectory import rk4_step
from edlfunnel.trajopt import (
    PathConstraint,
    TrajOptOptions,
    TrajOptProblem,
    rk4_step_jacobians,
    solve_trajopt,
)


@pytest.fixture(scope="module")
def oscillator():
    """A damped oscillator with one input: linear, so one RK4 step is a linear map."""
    q, v, a = sp.symbols("q v a")
    return System.from_sympy([q, v], [a], [v, -q - 0.2 * v + a], name="oscillator")


@pytest.fixture(scope="module")
def pendulum():
    th, om, tau = sp.symbols("theta omega tau")
    return System.from_sympy([th, om], [tau], [om, -sp.sin(th) - 0.1 * om + tau], name="pendulum")


def test_rk4_step_jacobians_match_finite_differences(pendulum):
    x, u, h = np.array([0.7, -0.3]), np.array([0.4]), 0.1
    x_next, A, B, c = rk4_step_jacobians(pendulum, x, u, h)

    def step(x_, u_, h_):
        return rk4_step(lambda s: pendulum.f(s, u_), x_, h_)

    eps = 1e-6
    A_fd = np.stack([(step(x + eps * e, u, h) - step(x - eps * e, u, h)) / (2 * eps) for e in np.eye(2)], -1)
    B_fd = (step(x, u + eps, h) - step(x, u - eps, h)) / (2 * eps)
    c_fd = (step(x, u, h + eps) - step(x, u, h - eps)) / (2 * eps)
    np.testing.assert_allclose(x_next, step(x, u, h), atol=1e-15)
    np.testing.assert_allclose(A, A_fd, atol=1e-8)
    np.testing.assert_allclose(B[:, 0], B_fd, atol=1e-8)
    np.testing.assert_allclose(c, c_fd, atol=1e-8)


def _discrete_lqr(A, B, Q, R, Qf, steps, x0):
    """Finite-horizon discrete LQR (backward Riccati recursion) and its optimal controls."""
    P, gains = Qf, []
    for _ in range(steps):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        gains.append(K)
    gains.reverse()
    x, us = x0, []
    for K in gains:
        u = -K @ x
        us.append(u)
        x = A @ x + B @ u
    return np.array(us)


def test_lq_problem_converges_in_two_iterations_to_riccati(oscillator):
    N, tf = 31, 3.0
    Q, R, Qf = np.diag([1.0, 0.1]), np.array([[0.5]]), np.diag([10.0, 1.0])
    x0 = np.array([1.0, -0.5])
    prob = TrajOptProblem(oscillator, x0, N, tf, Q=Q, R=R, Qf=Qf)
    res = solve_trajopt(prob, options=TrajOptOptions(trust_radius=100.0))
    assert res.report.converged and res.report.iterations <= 2
    _, A, B, _ = rk4_step_jacobians(oscillator, np.zeros(2), np.zeros(1), tf / (N - 1))
    u_lqr = _discrete_lqr(A, B, Q, R, Qf, N - 1, x0)
    np.testing.assert_allclose(res.trajectory.u[:-1], u_lqr, atol=1e-6)


def test_bounds_rate_and_terminal_constraints_hold(pendulum):
    N, tf = 41, 4.0
    prob = TrajOptProblem(
        pendulum, np.array([0.0, 0.0]), N, tf, R=np.eye(1),
        u_lower=np.array([-0.8]), u_upper=np.array([0.8]), rate_max=np.array([1.5]),
        terminal_indices=(0, 1), terminal_values=np.array([np.pi / 4, 0.0]),
    )
    res = solve_trajopt(prob)
    u = res.trajectory.u[:-1, 0]
    assert res.report.converged
    assert np.all(np.abs(u) <= 0.8 + 1e-7)
    assert np.all(np.abs(np.diff(u)) <= 1.5 * tf / (N - 1) + 1e-7)
    np.testing.assert_allclose(res.trajectory.x[-1], [np.pi / 4, 0.0], atol=1e-5)


def test_path_constraint_is_active_and_met(pendulum):
    def speed(x):
        grad = np.zeros_like(x)
        grad[:, 1] = 1.0
        return x[:, 1], grad

    prob = TrajOptProblem(
        pendulum, np.array([0.0, 0.0]), 41, 4.0, R=np.eye(1),
        terminal_indices=(0, 1), terminal_values=np.array([1.0, 0.0]),
        path_constraints=(PathConstraint("speed", speed, 0.4),),
    )
    res = solve_trajopt(prob)
    assert res.report.converged
    assert res.trajectory.x[:, 1].max() <= 0.4 + 1e-6
    assert res.trajectory.x[:, 1].max() >= 0.4 - 1e-3  # active


def test_free_final_time_minimum_time_double_integrator():
    q, v, a = sp.symbols("q v a")
    sys = System.from_sympy([q, v], [a], [v, a])
    prob = TrajOptProblem(
        sys, np.array([1.0, 0.0]), 41, 3.0, final_time_bounds=(0.5, 5.0), final_time_weight=1.0,
        R_rate=1e-4 * np.eye(1), u_lower=-np.ones(1), u_upper=np.ones(1),
        terminal_indices=(0, 1), terminal_values=np.zeros(2),
    )
    res = solve_trajopt(prob)
    assert res.report.converged
    assert res.final_time == pytest.approx(2.0, rel=0.03)  # bang-bang optimum t_f = 2


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(num_knots=2), "num_knots"),
        (dict(x0=np.array([np.nan, 0.0])), "x0"),
        (dict(final_time=-1.0), "final_time"),
        (dict(u_lower=np.zeros(3)), "u_lower"),
        (dict(rate_max=np.array([0.0])), "rate_max"),
    ],
)
def test_bad_problems_raise_naming_the_argument(pendulum, kwargs, match):
    base = dict(system=pendulum, x0=np.zeros(2), num_knots=11, final_time=1.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        solve_trajopt(TrajOptProblem(**base))
