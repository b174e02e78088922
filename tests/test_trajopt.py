"""Tests of edlfunnel.trajopt: SCvx on known problems."""

import numpy as np
import pytest
import sympy as sp

from edlfunnel.systems import System
from edlfunnel.trajectory import Trajectory, rk4_step, rollout
from edlfunnel.trajopt import (
    PathConstraint,
    TrajOptOptions,
    TrajOptProblem,
    dynamics_defects,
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
    assert res.report.success and res.report.iterations <= 2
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
    assert res.report.success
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
    assert res.report.success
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
    assert res.report.success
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


def _swing_up(pendulum, N):
    """The bounded-torque swing to 45 degrees of test_bounds_rate_and_terminal_constraints_hold, on N knots."""
    return TrajOptProblem(
        pendulum, np.array([0.0, 0.0]), N, 4.0, R=np.eye(1), u_lower=np.array([-0.8]), u_upper=np.array([0.8]),
        terminal_indices=(0, 1), terminal_values=np.array([np.pi / 4, 0.0]),
    )


def test_defect_is_the_rk4_local_error_against_an_independent_integration(pendulum):
    # A rollout under fixed controls meets its own RK4 steps exactly; against the exact flow
    # it is off by RK4's local error C h^5, so halving the step divides the defect by ~32.
    prob = _swing_up(pendulum, 11)
    defects = []
    for N in (11, 21):
        t = np.linspace(0.0, 4.0, N)
        u = 0.5 * np.sin(t)[:, None]
        traj = rollout(pendulum, np.array([0.3, 0.0]), t, u)
        measured = dynamics_defects(prob, traj)
        # Independent truth: 400 RK4 substeps per interval (error 400^-4 of one step's).
        fine = traj.x[:-1]
        for _ in range(400):
            fine = rk4_step(lambda s: pendulum.f(s, u[:-1]), fine, (t[1] - t[0]) / 400)
        np.testing.assert_allclose(measured, traj.x[1:] - fine, rtol=0, atol=1e-12)
        defects.append(np.abs(measured).max())
    assert defects[0] > 1e-6  # far above round-off: the check is not vacuous
    assert 20 < defects[0] / defects[1] < 40


def test_the_reported_defect_is_that_of_the_returned_trajectory(pendulum):
    res = solve_trajopt(_swing_up(pendulum, 41))
    assert res.report.success
    defect = np.abs(dynamics_defects(res.problem, res.trajectory)).max()
    assert res.report.dynamics_defect == pytest.approx(defect, rel=1e-9)
    assert 1e-10 < res.report.dynamics_defect <= res.options.defect_tolerance


def test_a_corrupted_trajectory_has_a_large_defect(pendulum):
    res = solve_trajopt(_swing_up(pendulum, 41))
    t, x, u = res.trajectory.t, res.trajectory.x, res.trajectory.u
    tolerance = res.options.defect_tolerance
    # A state moved by 1e-3 rad at knot 20: both intervals that touch it see it.
    moved = x.copy()
    moved[20, 0] += 1e-3
    defects = np.abs(dynamics_defects(res.problem, Trajectory(t, moved, u))).max(axis=1)
    assert defects[19] == pytest.approx(1e-3, rel=1e-2) and defects[20] > 0.5e-3
    assert np.delete(defects, [19, 20]).max() <= tolerance
    # A control changed by 0.1 on interval 10 (h = 0.1 s), the states left as they were:
    # knot 11 misses the flow by about h · 0.1 = 1e-2 in the angular rate.
    pushed = u.copy()
    pushed[10] += 0.1
    defects = np.abs(dynamics_defects(res.problem, Trajectory(t, x, pushed))).max(axis=1)
    assert defects[10] == pytest.approx(1e-2, rel=0.05)
    assert np.delete(defects, 10).max() <= tolerance


def test_too_coarse_a_grid_is_reported_not_converged(pendulum):
    # Six knots over 4 s (h = 0.8 s): SCvx solves the transcribed problem, but one RK4 step
    # per interval is 1e-3 from the pendulum's flow, and the solve says so.
    res = solve_trajopt(_swing_up(pendulum, 6))
    assert not res.report.success
    assert "more knots" in res.report.status
    assert res.report.dynamics_defect > 10 * res.options.defect_tolerance
    # The same problem passes with a looser tolerance, so it was the defect that failed it.
    loose = solve_trajopt(_swing_up(pendulum, 6), options=TrajOptOptions(defect_tolerance=1e-2))
    assert loose.report.success
