"""What `certified=True` promises, checked against the exact closed loop, and every way it used to be false.

Each case below reproduces a way the word used to be claimed wrongly; it must now raise a
clear error, or return a funnel that Monte Carlo of the exact closed loop and the
falsifier (inside the slices and on their boundaries) cannot beat.
"""

import dataclasses
import math

import numpy as np
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel.funnel.stage import DiscreteStage
from edlfunnel.trajectory import closed_loop_step


def assert_contains_the_exact_closed_loop(problem, funnel, n_trajectories=10_000, substeps=1, seed=5, rtol=1e-12):
    """Monte Carlo of the exact closed loop stays inside every slice.

    ``rtol`` only absorbs round-off: samples drawn on the boundary of S_1 = F_1 evaluate to
    ρ_1 (1 ± 1e-16).
    """
    mc = ef.monte_carlo(problem, n_trajectories=n_trajectories, seed=seed, substeps=substeps)
    ratio = mc.rho / funnel.rho
    assert np.all(ratio <= 1.0 + rtol), f"Monte Carlo leaves slice {int(np.argmax(ratio))}: ratio {ratio.max():.6g}"
    return ratio


def assert_falsifier_finds_nothing(problem, funnel, **kwargs):
    options = dict(condition="exact step", n_starts=12, pool=600, iterations=25) | kwargs
    verdict = ef.falsify(problem, funnel, **options)
    assert verdict.max_margin <= 0.0, f"counterexample at step {verdict.frame['margin'].idxmax()}"
    return verdict


def test_the_default_dubins_funnel_is_certified_for_the_exact_step():
    problem = ef.scenarios.dubins()
    funnel = ef.sampling_sos(problem)
    assert funnel.certified and funnel.guarantee == "exact step" and funnel.success
    assert_contains_the_exact_closed_loop(problem, funnel)
    verdict = assert_falsifier_finds_nothing(problem, funnel)
    assert verdict.frame["margin"].max() > -0.05  # the search gets close: the funnel is tight somewhere


def test_a_drifting_reference_is_refused_by_the_paper_stage_and_handled_by_the_discrete_one():
    x, v, u = sp.symbols("x v u")
    system = ef.System.from_sympy([x, v], [u], [v, u - 0.5 * v + 1.0])
    t = np.linspace(0, 1, 11)
    reference = ef.Trajectory(t, np.zeros((11, 2)), np.zeros((11, 1)))  # not a trajectory: v' = 1 at rest
    P, K = ef.tvlqr(system, reference, np.eye(2), np.eye(1), np.eye(2))
    problem = ef.FunnelProblem(system, reference, P, K, ef.Ellipsoid(P[0] / 0.01))
    with pytest.raises(ValueError, match="not an RK4 trajectory"):
        ef.sampling_sos(problem, stage="paper")
    funnel = ef.sampling_sos(problem)
    assert funnel.certified
    assert_contains_the_exact_closed_loop(problem, funnel, n_trajectories=2000)
    assert funnel.rho[-1] > 0.2  # Monte Carlo ends at 0.239: the drift is in the funnel now


@pytest.mark.parametrize("matrix, interior_max", [(4.0, 0.0741), (2.0, 0.0741)])
def test_a_folding_step_map_is_certified_on_the_whole_slice(matrix, interior_max):
    # x' = -x^3 with a unit step: the order-3 model x - x^3 of the RK4 map folds at
    # |x| = 0.577, inside the slices |x| <= 0.71 (M = 4) and |x| <= 1 (M = 2), so its
    # maximum 0.0741 is inside, while the boundary gives 0.0625 and 0.
    x = sp.Symbol("x")
    system = ef.System.from_sympy([x], [], [-x**3])
    reference = ef.Trajectory(np.array([0.0, 1.0]), np.zeros((2, 1)), np.zeros((2, 0)))
    problem = ef.FunnelProblem(system, reference, np.ones((2, 1, 1)), np.zeros((2, 0, 1)),
                               ef.Ellipsoid(np.array([[matrix]])))
    model = ef.sampling_sos(problem, order=3, remainder=False)
    assert model.guarantee == "Taylor model" and not model.certified and model.success
    assert model.diagnostics["variety"].iloc[0] == "ball"  # the injectivity proof fails, the ball is certified
    assert model.rho[1] == pytest.approx(interior_max, rel=1e-3)
    assert model.rho[1] >= 0.5 * (0.5773502691896258 - 0.5773502691896258**3) ** 2
    # The exact unit RK4 step is far from any low-order model on these slices: the
    # remainder bound says so, and no certificate is claimed.
    with pytest.raises(ef.CertificateError, match="remainder"):
        ef.sampling_sos(problem, order=3)
    # On a slice where the Taylor model describes the step, the exact step is certified.
    small = dataclasses.replace(problem, initial_set=ef.Ellipsoid(np.array([[50.0]])))
    funnel = ef.sampling_sos(small, order=3)
    assert funnel.certified
    grid = np.linspace(-1, 1, 20_001)[:, None] * math.sqrt(2.0 / 50.0)
    after = closed_loop_step(system, reference, small.K, 0, grid)
    assert 0.5 * np.max(after**2) <= funnel.rho[1] <= 1.01 * 0.5 * np.max(after**2)


@pytest.mark.parametrize("expression, name", [
    (lambda x: sp.Piecewise((-x, x < 0), (2 * x, True)), "Piecewise"),
    (lambda x: sp.Abs(x), "Abs"),
    (lambda x: sp.Max(x, 0), "Max"),
    (lambda x: sp.sign(x) * x, "sign"),
    (lambda x: sp.floor(x), "floor"),
    (lambda x: sp.Function("g")(x), "undefined function"),
    (lambda x: x / 0, "not finite"),
    (lambda x: sp.atan(x), "atan"),
])
def test_non_smooth_dynamics_are_refused_when_the_system_is_built(expression, name):
    x = sp.Symbol("x")
    with pytest.raises(ValueError, match=name):
        ef.System.from_sympy([x], [], [expression(x)])


def test_high_order_taylor_expansions_are_fast_or_fail_fast_with_their_size():
    # Order 12 in 3 variables used to hang in symbolic differentiation for more than 600 s;
    # Taylor-model arithmetic computes it directly.
    x, y, u = sp.symbols("x y u")
    system = ef.System.from_sympy([x, y], [u], [y * sp.cos(x), u - sp.sin(y)])
    expansion = system.taylor(np.zeros(2), np.zeros(1), order=12)
    d = 0.3 * np.array([[0.2, -0.5, 0.4]])
    exact = system.f(d[:, :2], d[:, 2:])
    np.testing.assert_allclose(expansion(d), exact, atol=1e-12)
    entry = ef.models.entry_system()
    with pytest.raises(ValueError, match="tensor entries"):
        entry.taylor(ef.scenarios.msl_entry().reference.x[0], np.zeros(1), order=12)


def test_options_that_did_nothing_are_validated_or_honoured():
    problem = ef.scenarios.dubins(n_knots=21)
    for call in (lambda: ef.monte_carlo(problem, substeps=0), lambda: ef.monte_carlo(problem, substeps=-1),
                 lambda: ef.rollout(problem.system, np.zeros(3), problem.t, problem.reference.u, substeps=0),
                 lambda: ef.simulate_closed_loop(problem.system, problem.reference, problem.K, np.zeros((1, 3)),
                                                 substeps=0),
                 lambda: ef.sampling_sos(problem, max_rounds=-1),
                 lambda: ef.sampling_sos(problem, goal=1.0),
                 lambda: ef.sampling_sos(problem, direction="backward", goal=1.0, initial_level=0.1),
                 lambda: ef.sampling_sos(problem, sample_factor=float("nan")),
                 lambda: ef.sampling_sos(problem, solver_options={"max_iter": 0})):
        with pytest.raises(ValueError):
            call()
    funnel = ef.sampling_sos(problem)
    with pytest.raises(ValueError, match="n_starts"):
        ef.falsify(problem, funnel, n_starts=0)
    with pytest.raises(ValueError, match="substeps"):
        ef.falsify(problem, funnel, substeps=0)
    # An initial level below the initial set's is honoured, and the funnel then does not claim S_1.
    below = ef.sampling_sos(problem, initial_level=0.5 * problem.initial_rho())
    assert below.success and not below.certified and "initial set is not inside" in below.message
    with pytest.raises(TypeError, match="unknown option"):
        ef.sampling_sos(problem, ordre=2)


def test_a_vacuous_funnel_is_refused_not_returned():
    # Dubins with wind 0.1 over 11 knots: the levels explode (5.6e133 used to be "certified").
    problem = ef.scenarios.dubins(n_knots=11, wind=0.1)
    with pytest.raises(ef.CertificateError) as info:
        ef.sampling_sos(problem)
    assert info.value.knot is not None


def test_the_remainder_is_exactly_zero_when_the_order_captures_the_dynamics(rng):
    # A linear closed loop: the RK4 step is linear, so the order-1 model is exact.
    n = 3
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, 1))
    xs, us = sp.symbols("x0:3"), sp.symbols("u0:1")
    system = ef.System.from_sympy(xs, us, list(sp.Matrix(A) * sp.Matrix(xs) + sp.Matrix(B) * sp.Matrix(us)))
    t = 0.05 * np.arange(8)
    reference = ef.Trajectory(t, np.zeros((8, n)), np.zeros((8, 1)))
    spd = [M @ M.T + n * np.eye(n) for M in rng.standard_normal((9, n, n))]
    problem = ef.FunnelProblem(system, reference, np.stack(spd[:8]), rng.standard_normal((8, 1, n)),
                               ef.Ellipsoid(spd[8]))
    funnel = ef.sampling_sos(problem, order=1)
    assert funnel.certified
    assert np.all(funnel.diagnostics["remainder"].iloc[:-1] == 0.0)
    exact = ef.funnel.linear_stage_levels(problem, "discrete")
    np.testing.assert_allclose(funnel.rho, exact, rtol=1e-5)
    assert np.all(funnel.rho >= exact * (1 - 1e-9))


def test_the_remainder_bound_of_minus_x_plus_sin_x_is_above_the_true_one_and_close_to_it():
    # x' = -x + sin x = -x³/6 + …: the Taylor model of the step has a remainder, which its
    # interval must enclose on the whole slice, and not by much (a factor 20).
    x = sp.Symbol("x")
    system = ef.System.from_sympy([x], [], [-x + sp.sin(x)])
    reference = ef.Trajectory(np.array([0.0, 0.5]), np.zeros((2, 1)), np.zeros((2, 0)))
    problem = ef.FunnelProblem(system, reference, np.ones((2, 1, 1)), np.zeros((2, 0, 1)),
                               ef.Ellipsoid(np.array([[2.0]])))
    rho = problem.initial_rho()
    z = np.linspace(-1, 1, 40_001)[:, None]
    v = np.zeros((z.shape[0], 0))
    for order in (1, 2, 3):
        stage = DiscreteStage(problem, 0, order=order)
        model = stage.model(rho)
        xbar, _ = stage.physical(z, v, rho)
        exact = closed_loop_step(system, reference, problem.K, 0, xbar) @ stage.next_chol
        gap = float(np.max(np.abs(exact - model(z, v))))
        assert 0 < gap <= model.interval <= 20 * gap
    # And the certified level is above the exact maximum, by little.
    funnel = ef.sampling_sos(problem)
    top = 0.5 * float(np.max(exact**2))
    assert top <= funnel.rho[1] <= top * 1.05  # measured 1.039: the tail and interval of a slice |x| <= 1


def test_verify_rechecks_stored_certificates_and_catches_a_perturbed_gram():
    problem = ef.scenarios.dubins(n_knots=11)
    funnel = ef.sampling_sos(problem)
    report = ef.verify(funnel)
    assert report.success and len(report.frame) == 10
    tampered = list(funnel.certificates)
    bad = tampered[4]
    blocks = [np.array(g) for g in bad.gram]
    blocks[0] = blocks[0] + 0.05 * np.eye(blocks[0].shape[0])
    tampered[4] = dataclasses.replace(bad, gram=tuple(blocks))
    with pytest.raises(ValueError, match="step 4 -> 5: the certificate itself changed"):
        dataclasses.replace(funnel, certificates=tuple(tampered))  # a changed certificate backs no claim
    broken = dataclasses.replace(funnel, certificates=tuple(tampered), certified=False, guarantee="none")
    verdict = ef.verify(broken)
    assert not verdict.success and not verdict.frame["holds"].iloc[4] and verdict.frame["holds"].drop(4).all()


def _linear_tracking_problem(A, B, K, n_knots=5, duration=1.0, level=0.02):
    """ẋ = A x + B u about x* = 0, u* = 0 with a constant gain, and unit-metric slices."""
    n, m = B.shape
    x, u = sp.symbols(f"x0:{n}"), sp.symbols(f"u0:{m}")
    dynamics = sp.Matrix(A) * sp.Matrix(x) + sp.Matrix(B) * sp.Matrix(u)
    system = ef.System.from_sympy(list(x), list(u), list(dynamics))
    t = np.linspace(0.0, duration, n_knots)
    reference = ef.Trajectory(t, np.zeros((n_knots, n)), np.zeros((n_knots, m)))
    P = np.tile(np.eye(n), (n_knots, 1, 1))
    problem = ef.FunnelProblem(system, reference, P, np.tile(K, (n_knots, 1, 1)), ef.Ellipsoid(np.eye(n) / level))
    return problem, ef.linear_ellipsoid(problem)


def _rk4_polynomial(M, substeps):
    step = sum(np.linalg.matrix_power(M / substeps, j) / math.factorial(j) for j in range(5))
    return np.linalg.matrix_power(step, substeps)


@pytest.mark.parametrize("substeps", [1, 2])
def test_rk4_gap_of_a_scalar_loop_is_the_closed_form(substeps):
    # One state: the gap is |R(hA) − e^{hA}| times the slice radius, in the next radius.
    problem, funnel = _linear_tracking_problem(np.array([[0.5]]), np.array([[1.0]]), np.array([[2.0]]))
    A_cl, h = -1.5, 0.25
    error = abs(_rk4_polynomial(np.array([[A_cl * h]]), substeps)[0, 0] - math.exp(A_cl * h))
    exact = error * np.sqrt(funnel.rho[:-1] / funnel.rho[1:])
    gaps = ef.funnel.diagnostics.rk4_gap(problem, funnel, n_points=10, substeps=substeps)
    np.testing.assert_allclose(gaps, exact, rtol=1e-4)


def test_rk4_gap_of_a_linear_loop_approaches_the_largest_singular_value():
    # On a non-normal 2-state loop, in the funnel's own metric P (here not the problem's, as
    # for shape-optimised funnels), the gap is the largest ‖C_{k+1}ᵀ (R − e^{hA}) x̄‖ / √(2ρ_{k+1})
    # over the slice: the largest singular value of C_{k+1}ᵀ (R − e^{hA}) L_k over √(2ρ_{k+1}),
    # which boundary samples approach from below.
    from scipy.linalg import expm

    A, B, K = np.array([[0.0, 1.0], [-2.0, -0.3]]), np.array([[0.0], [1.0]]), np.array([[3.0, 1.0]])
    metric = np.array([[4.0, 0.5], [0.5, 1.0]])
    problem, funnel = _linear_tracking_problem(A, B, K, n_knots=3, duration=0.8)
    funnel = dataclasses.replace(funnel, P=np.tile(metric, (3, 1, 1)))
    M = (A - B @ K) * 0.4
    difference = np.linalg.cholesky(metric).T @ (_rk4_polynomial(M, 1) - expm(M))
    exact = [np.linalg.norm(difference @ funnel.slice(k).whitening, 2) / math.sqrt(2.0 * funnel.rho[k + 1])
             for k in range(2)]
    gaps = ef.funnel.diagnostics.rk4_gap(problem, funnel, n_points=400, seed=1)
    assert np.all(gaps <= np.array(exact) * (1 + 1e-6))
    assert np.all(gaps >= 0.99 * np.array(exact))
    assert ef.funnel.diagnostics.rk4_gap(problem, funnel, 1, n_points=400, seed=1) == gaps[1]


def test_rk4_gap_refuses_bad_arguments():
    problem, funnel = _linear_tracking_problem(np.array([[0.5]]), np.array([[1.0]]), np.array([[2.0]]))
    with pytest.raises(ValueError, match="knots"):
        ef.funnel.diagnostics.rk4_gap(problem, funnel, knots=[4])
    with pytest.raises(ValueError, match="n_points"):
        ef.funnel.diagnostics.rk4_gap(problem, funnel, n_points=1)
    with pytest.raises(ValueError, match="substeps"):
        ef.funnel.diagnostics.rk4_gap(problem, funnel, substeps=0)
