import numpy as np

from edlfunnel import System
import pytest
from scipy.linalg import expm

from edlfunnel import Trajectory, rollout, simulate_closed_loop
from edlfunnel.models import dubins_car
from edlfunnel.scenarios import dubins


def test_rk4_rollout_of_a_linear_system_is_the_quartic_exponential(rng):
    # On x' = A x one RK4 step is exactly sum_{j<=4} (hA)^j / j!, which tends to expm(hA).
    A = rng.standard_normal((3, 3))
    system = System.linear(A, np.zeros((3, 1)))
    t = np.linspace(0.0, 1.0, 21)
    x0 = rng.standard_normal(3)
    traj = rollout(system, x0, t, np.zeros((21, 1)))
    hA = 0.05 * A
    step = np.eye(3) + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    np.testing.assert_allclose(traj.x[-1], np.linalg.matrix_power(step, 20) @ x0, rtol=1e-12)
    np.testing.assert_allclose(traj.x[-1], expm(A) @ x0, rtol=1e-5)


@pytest.mark.parametrize("controller", ["tracking", "zoh"])
def test_closed_loop_from_the_reference_stays_on_it(controller):
    problem = dubins(n_knots=31)
    states = simulate_closed_loop(problem.system, problem.reference, problem.K, problem.reference.x[:1], controller=controller)
    np.testing.assert_allclose(states[:, 0, :], problem.reference.x, atol=1e-12)


def test_feedback_reduces_the_final_error(rng):
    problem = dubins(n_knots=61)
    x0 = problem.reference.x[0] + np.array([0.1, -0.1, 0.1])
    open_loop = rollout(problem.system, x0, problem.t, problem.reference.u)
    closed = simulate_closed_loop(problem.system, problem.reference, problem.K, x0[None])
    assert np.linalg.norm(closed[-1, 0] - problem.reference.x[-1]) < 0.2 * np.linalg.norm(open_loop.x[-1] - problem.reference.x[-1])


def test_trajectory_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        Trajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="x must have 3 rows"):
        Trajectory(np.array([0.0, 1.0, 2.0]), np.zeros((2, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="u contains NaN"):
        Trajectory(np.array([0.0, 1.0]), np.zeros((2, 2)), np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="controller"):
        problem = dubins(n_knots=5)
        simulate_closed_loop(problem.system, problem.reference, problem.K, problem.reference.x[:1], controller="frozen")
    with pytest.raises(ValueError, match="x0 must have shape"):
        rollout(dubins_car(), np.zeros(2), np.linspace(0, 1, 3), np.zeros((3, 1)))


def test_rollout_stops_on_the_event_by_linear_interpolation():
    # x' = 1 from x = 0: the event 0.35 - x is linear in time, so the interpolated end is exact.
    system = System.linear(np.zeros((1, 1)), np.ones((1, 1)))
    t = np.linspace(0.0, 1.0, 11)
    traj = rollout(system, np.zeros(1), t, np.ones((11, 1)), stop=lambda x: 0.35 - x[0])
    np.testing.assert_allclose(traj.t, [0.0, 0.1, 0.2, 0.3, 0.35], rtol=1e-12)
    np.testing.assert_allclose(traj.x[-1], [0.35], rtol=1e-12)
    assert traj.u.shape == (5, 1)
    # Decay x' = -x from 1 to 0.5: the end lies on the event to second order in the step.
    decay = System.linear(-np.eye(1), np.zeros((1, 1)))
    t = np.linspace(0.0, 2.0, 41)
    end = rollout(decay, np.ones(1), t, np.zeros((41, 1)), stop=lambda x: x[0] - 0.5)
    assert abs(end.x[-1, 0] - 0.5) < 0.05**2 and abs(end.t[-1] - np.log(2.0)) < 0.05**2
    # An event that never fires leaves the grid whole; one that has fired already is an error.
    whole = rollout(decay, np.ones(1), t, np.zeros((41, 1)), stop=lambda x: x[0] - 0.01)
    np.testing.assert_array_equal(whole.t, t)
    with pytest.raises(ValueError, match="stop"):
        rollout(decay, np.ones(1), t, np.zeros((41, 1)), stop=lambda x: x[0] - 2.0)


def test_one_rk4_runs_on_taylor_models_and_arrays_alike(rng):
    # The tracking step in Taylor-model arithmetic is the array step on every point of its
    # domain up to the remainder: here a linear closed loop, whose order-1 model is exact,
    # evaluated at sampled points of the ball against closed_loop_step at those points.
    from edlfunnel.taylor_models import ModelVector, model_space
    from edlfunnel.trajectory import closed_loop_step, tracking_rk4_step

    A = rng.standard_normal((2, 2))
    B = rng.standard_normal((2, 1))
    system = System.linear(A, B)
    t = np.array([0.0, 0.1])
    reference = rollout(system, np.array([0.3, -0.2]), t, np.array([[0.5], [0.5]]))
    K = rng.standard_normal((2, 1, 2))
    space = model_space(2, 1, remainders=True, balls=(2,))
    x = space.affine(reference.x[:1], np.eye(2)[None] * 0.1)
    gain, u_ref = K[0], reference.u[0]

    def closed_loop(xs, xr):
        u = [u_ref[0] - sum(gain[0, j] * (xs[j] - xr[:, j]) for j in range(2))]
        return ModelVector(system.taylor_models(xs, u))

    models, _ = tracking_rk4_step(closed_loop, lambda xr: system.f(xr, u_ref), ModelVector(x), reference.x[:1],
                                  np.array([[0.1]]))
    y = rng.standard_normal((50, 2))
    y /= np.linalg.norm(y, axis=1, keepdims=True) * rng.uniform(1.0, 2.0, (50, 1))
    exact = closed_loop_step(system, reference, K, 0, reference.x[0] + 0.1 * y)
    linear = np.stack([m.coefficients[0, 0] + y @ m.coefficients[1:3, 0] for m in models], axis=1)
    assert np.allclose(linear, exact, rtol=0, atol=1e-13)
    assert all(float(m.remainder[0]) < 1e-13 for m in models)
