"""Regions of attraction: Van der Pol against the classical SOS value and brute force."""

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_lyapunov

from edlfunnel import System
from edlfunnel.roa import RegionOfAttraction, region_of_attraction


@pytest.fixture(scope="module")
def van_der_pol():
    """Van der Pol in reversed time, mu = 1, and S from A'S + SA = -I."""
    x1, x2 = sp.symbols("x1 x2")
    system = System.from_sympy([x1, x2], [], [-x2, x1 + (x1**2 - 1) * x2], name="van der pol (reversed)")
    A = system.jacobians(np.zeros(2))[0]
    return system, solve_continuous_lyapunov(A.T, -np.eye(2))


def brute_force_level(system, S, count=200_001):
    """min V over {Vdot = 0} minus 0: along each ray Vdot(tau u) = tau^2 a(u) + tau^4 b(u)."""
    angle = np.linspace(0.0, np.pi, count)
    u = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    vdot = lambda x: 2 * np.einsum("mi,ij,mj->m", x, S, system.f(x))  # noqa: E731
    quartic = (vdot(2 * u) - 4 * vdot(u)) / 12
    quadratic = vdot(u) - quartic
    with np.errstate(divide="ignore"):
        tau2 = -quadratic / quartic
    crossing = tau2 > 0
    return float(np.min(tau2[crossing] * np.einsum("mi,ij,mj->m", u, S, u)[crossing]))


@pytest.fixture(scope="module")
def results(van_der_pol):
    system, S = van_der_pol
    return {m: region_of_attraction(system, S, m) for m in ("sampling", "multiplier")}


def test_both_methods_agree_with_each_other_and_with_brute_force(van_der_pol, results):
    system, S = van_der_pol
    truth = brute_force_level(system, S)
    sampling, multiplier = results["sampling"], results["multiplier"]
    assert sampling.status == multiplier.status == "optimal"
    np.testing.assert_allclose(sampling.rho, multiplier.rho, rtol=1e-6)
    # V = xᵀSx with this S makes the classical certificate tight (≈ 2.3045).
    np.testing.assert_allclose(multiplier.rho, truth, rtol=1e-6)
    assert multiplier.rho <= truth * (1 + 1e-7) and sampling.rho <= truth * (1 + 1e-7)
    assert sampling.n_samples >= sampling.options["hilbert"] == sampling.options["rank"]
    assert sampling.residual < 1e-5 and multiplier.residual < 1e-8


def test_trajectories_from_the_sampled_region_converge(van_der_pol, results):
    system, S = van_der_pol
    roa = results["sampling"]
    angle = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    directions = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    starts = directions * np.sqrt(0.99 * roa.rho / np.einsum("mi,ij,mj->m", directions, S, directions))[:, None]
    assert roa.contains(starts).all() and not roa.contains(1.05 * starts).any()
    for x0 in starts:
        end = solve_ivp(lambda t, x: system.f(x), (0.0, 30.0), x0, rtol=1e-9, atol=1e-12).y[:, -1]
        assert np.linalg.norm(end) < 1e-3


def test_result_type(results):
    roa = results["multiplier"]
    assert isinstance(roa, RegionOfAttraction) and roa.method == "multiplier" and roa.n_samples == 0
    assert roa.options["d"] == 1 and roa.options["multiplier_degree"] == 0
    with pytest.raises(AttributeError):
        roa.rho = 1.0


def test_non_autonomous_or_non_polynomial_systems_are_rejected(van_der_pol):
    x, u, w = sp.symbols("x u w")
    with pytest.raises(ValueError, match="autonomous"):
        region_of_attraction(System.from_sympy([x], [u], [-x + u]), np.eye(1))
    with pytest.raises(ValueError, match="autonomous"):
        region_of_attraction(System.from_sympy([x], [], [-x + w], disturbance=[w]), np.eye(1))
    with pytest.raises(ValueError, match="polynomial"):
        region_of_attraction(System.from_sympy([x], [], [-sp.sin(x)]), np.eye(1))
    with pytest.raises(ValueError, match="equilibrium"):
        region_of_attraction(System.from_sympy([x], [], [1 - x]), np.eye(1))
    system, S = van_der_pol
    with pytest.raises(ValueError, match="method"):
        region_of_attraction(system, S, "bisection")
    with pytest.raises(ValueError, match="d must be"):
        region_of_attraction(system, S, d=0)
    with pytest.raises(ValueError, match="V must be positive definite"):
        region_of_attraction(system, -S)


def test_a_higher_multiplier_degree_does_not_lower_the_level(van_der_pol, results):
    system, S = van_der_pol
    for method in ("sampling", "multiplier"):
        higher = region_of_attraction(system, S, method, d=2)
        assert higher.status == "optimal"
        assert higher.rho >= results[method].rho * (1 - 1e-5)
