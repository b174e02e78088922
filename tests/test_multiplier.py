"""Multiplier (S-procedure) SOS funnel: closed forms, agreement with sampling SOS, size limits."""

import numpy as np
import pytest
import sympy as sp

from edlfunnel import Ellipsoid, FunnelProblem, System, rollout, sampling_sos, tvlqr
from edlfunnel.funnel.multiplier_sos import _MultiplierProgram, _stage_coefficients, multiplier_sos
from edlfunnel.funnel.stage import build_stages
from edlfunnel.polynomials import evaluate_basis
from edlfunnel.funnel import linear_stage_levels
from edlfunnel.scenarios import dubins, random_linear


def disturbed_dubins(kind="speed", n_knots=11, horizon=3.0, radius=0.02):
    """Dubins car with two disturbances: speed and turn-rate errors, or additive velocities."""
    x, y, theta, omega, w1, w2 = sp.symbols("x y theta omega w1 w2")
    if kind == "speed":
        rhs = [(1 + w1) * sp.cos(theta), (1 + w1) * sp.sin(theta), omega + w2]
    else:
        rhs = [sp.cos(theta) + w1, sp.sin(theta) + w2, omega]
    system = System.from_sympy([x, y, theta], [omega], rhs, disturbance=[w1, w2])
    t = np.linspace(0.0, horizon, n_knots)
    reference = rollout(system, np.zeros(3), t, (0.8 * np.sin(2 * np.pi * t / 6.0))[:, None])
    Q = np.diag([10.0, 10.0, 1.0])
    P, K = tvlqr(system, reference, Q, np.array([[0.5]]), 10 * Q)
    initial = Ellipsoid(np.diag(2.0 / np.full(3, 0.1) ** 2))
    return FunnelProblem(system, reference, P, K, initial, Ellipsoid(2.0 / radius**2 * np.eye(2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("order", [1, 3])
def test_multiplier_sos_matches_the_linear_closed_form(seed, order):
    problem = random_linear(seed=np.random.default_rng(seed), n=3 + seed)
    funnel = multiplier_sos(problem, order=order)
    exact = linear_stage_levels(problem, stage="paper")  # multiplier SOS certifies the paper's stage
    assert funnel.success and funnel.method == "multiplier_sos" and funnel.guarantee == "first-order condition"
    np.testing.assert_allclose(funnel.rho, exact, rtol=1e-4)
    assert np.all(funnel.rho >= exact * (1 - 1e-9))  # rounded up, never below


@pytest.mark.parametrize("kind", ["speed", "additive"])
def test_stage_coefficients_reproduce_the_sampled_stage_function(kind, rng):
    problem = disturbed_dubins(kind, n_knots=4)
    stage = build_stages(problem, "paper", 3)[1]
    program = _MultiplierProgram(3, 2, 2, "CLARABEL", None)
    coefficients = _stage_coefficients(stage, 0.37, program.exponents)
    points = rng.standard_normal((50, 5))
    np.testing.assert_allclose(evaluate_basis(points, program.exponents) @ coefficients,
                               stage.values(points[:, :3], points[:, 3:], 0.37), rtol=1e-12, atol=1e-12)


def test_multiplier_and_sampling_sos_agree_on_dubins():
    problem = dubins(n_knots=21)
    multiplier = multiplier_sos(problem)
    sampling = sampling_sos(problem, stage="paper")
    assert multiplier.success and sampling.success
    np.testing.assert_allclose(multiplier.rho, sampling.rho, rtol=1e-4)
    frame = multiplier.diagnostics
    assert (frame["gram_size"].iloc[:-1] == 10).all() and (frame["rows"].iloc[:-1] == 35).all()
    assert list(multiplier.timing) == ["total", "solver", "stages"]
    assert 0 < multiplier.timing["solver"] < multiplier.timing["total"]


@pytest.mark.parametrize("kind", ["speed", "additive"])
def test_multiplier_and_sampling_sos_agree_with_a_disturbance(kind):
    problem = disturbed_dubins(kind)
    multiplier = multiplier_sos(problem)
    sampling = sampling_sos(problem, stage="paper")
    assert multiplier.success and sampling.success
    np.testing.assert_allclose(multiplier.rho, sampling.rho, rtol=1e-3)
    # Neither is below the true maximum of the stage function on sphere x ball (brute force).
    stages = build_stages(problem, "paper", 3)
    rng = np.random.default_rng(5)
    z = rng.standard_normal((20000, 3))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    v = rng.standard_normal((20000, 2))
    v *= (rng.random(20000) ** 0.5 / np.linalg.norm(v, axis=1))[:, None]
    v[:10000] /= np.linalg.norm(v[:10000], axis=1, keepdims=True)  # half on the boundary sphere
    for k in range(problem.n_knots - 1):
        worst = stages[k].values(z, v, multiplier.rho[k]).max() * multiplier.rho[k]
        assert worst <= multiplier.rho[k + 1] * (1 + 1e-9)
        assert worst >= 0.99 * multiplier.rho[k + 1]  # and the bound is tight


def test_too_large_programs_are_refused_before_building():
    problem = dubins(n_knots=3)
    with pytest.raises(ValueError, match="too large to solve: Gram size 10 > max_gram_size 9"):
        multiplier_sos(problem, max_gram_size=9)
    with pytest.raises(ValueError, match="multiplier_degree"):
        multiplier_sos(problem, multiplier_degree=1)


def test_a_larger_multiplier_degree_gives_the_same_funnel():
    problem = dubins(n_knots=6)
    np.testing.assert_allclose(
        multiplier_sos(problem, multiplier_degree=4).rho, multiplier_sos(problem).rho, rtol=1e-5
    )


def test_a_step_that_fails_its_identity_check_is_flagged_at_its_step():
    # The coefficient identity's residual must be at most tol (relative to max(1, β)): set
    # between the largest residual of a free run and the next largest, it fails exactly the
    # step with the largest one.
    from edlfunnel import CertificateError
    from edlfunnel.scenarios import dubins

    problem = dubins(n_knots=11)
    free = multiplier_sos(problem)
    steps = free.diagnostics.iloc[:-1]
    residuals = steps["residual_max"].to_numpy() / np.maximum(1.0, np.abs(steps["beta"].to_numpy()))
    k = int(np.argmax(residuals))
    tol = float(np.sqrt(residuals[k] * np.max(np.delete(residuals, k))))
    flagged = multiplier_sos(problem, tol=tol, on_failure="flag")
    assert not flagged.success and not flagged.certified and flagged.guarantee == "first-order condition"
    frame = flagged.diagnostics
    assert np.flatnonzero(~frame["checked"].to_numpy(dtype=bool)).tolist() == [k]
    assert f"1 step(s) failed their check: step {k} -> {k + 1}: multiplier certificate not verified" in flagged.message
    # Before it, the free run's levels; at it, the solver's β without the margin that the
    # unverified identity cannot justify.
    np.testing.assert_array_equal(flagged.rho[: k + 1], free.rho[: k + 1])
    assert flagged.rho[k + 1] == frame["beta"].iloc[k] * flagged.rho[k]
    np.testing.assert_allclose(free.rho[k + 1], (frame["beta"].iloc[k] + frame["residual_bound"].iloc[k])
                               * free.rho[k], rtol=1e-12)
    assert np.isnan(flagged.certificates[k].margin) and not flagged.certificates[k].checked
    with pytest.raises(CertificateError, match=rf"^step {k} -> {k + 1}: multiplier certificate not verified") as failure:
        multiplier_sos(problem, tol=tol)
    assert failure.value.knot == k
    done = failure.value.funnel
    assert done.success and done.n_knots == k + 1
    np.testing.assert_array_equal(done.rho, free.rho[: k + 1])
    np.testing.assert_array_equal(done.rho, multiplier_sos(problem.segment(0, k + 1)).rho)
