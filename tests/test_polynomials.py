import math

import numpy as np
import pytest
from numpy.polynomial import hermite_e

from edlfunnel.polynomials import PolynomialMap, evaluate_basis, monomial_exponents


def random_map(rng, n_out=2, q=3, degree=3):
    tensors = [rng.standard_normal(n_out)]
    for j in range(1, degree + 1):
        t = rng.standard_normal((n_out,) + (q,) * j)
        # symmetrise over the variable indices
        sym = np.zeros_like(t)
        perms = list(__import__("itertools").permutations(range(1, j + 1)))
        for perm in perms:
            sym += np.transpose(t, (0,) + perm)
        tensors.append(sym / len(perms))
    return PolynomialMap(tuple(tensors))


def test_exponent_count_matches_binomial():
    for q, r in [(1, 4), (3, 3), (6, 4)]:
        assert monomial_exponents(q, r).shape == (math.comb(q + r, r), q)
    assert monomial_exponents(3, 4, min_degree=2).shape[0] == math.comb(7, 4) - math.comb(4, 1)


def test_hermite_matches_numpy(rng):
    points = rng.standard_normal((20, 2))
    exponents = np.array([[3, 0], [2, 4], [0, 5]])
    values = evaluate_basis(points, exponents, "hermite")
    for col, (a, b) in enumerate(exponents):
        expected = hermite_e.hermeval(points[:, 0], np.eye(6)[a]) * hermite_e.hermeval(points[:, 1], np.eye(6)[b])
        np.testing.assert_allclose(values[:, col], expected, rtol=1e-12, atol=1e-12)


def test_monomial_and_hermite_span_the_same_space(rng):
    points = rng.standard_normal((60, 3))
    exponents = monomial_exponents(3, 3)
    mono = evaluate_basis(points, exponents, "monomial")
    herm = evaluate_basis(points, exponents, "hermite")
    coeffs, *_ = np.linalg.lstsq(mono, herm, rcond=None)
    np.testing.assert_allclose(mono @ coeffs, herm, atol=1e-9)


def test_to_monomials_reproduces_evaluation(rng):
    poly = random_map(rng)
    points = rng.standard_normal((15, 3))
    exponents, coefficients = poly.to_monomials()
    np.testing.assert_allclose(evaluate_basis(points, exponents) @ coefficients.T, poly(points), rtol=1e-10, atol=1e-10)


def test_substitute_is_composition(rng):
    poly = random_map(rng)
    transform = rng.standard_normal((3, 2))
    z = rng.standard_normal((10, 2))
    np.testing.assert_allclose(poly.substitute(transform)(z), poly(z @ transform.T), rtol=1e-10, atol=1e-10)


def test_jacobian_matches_finite_differences(rng):
    poly = random_map(rng)
    y = rng.standard_normal((4, 3))
    h = 1e-6
    fd = np.stack([(poly(y + h * e) - poly(y - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(poly.jacobian(y), fd, rtol=1e-6, atol=1e-6)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="family"):
        evaluate_basis(np.zeros((1, 1)), np.zeros((1, 1), int), "legendre")
    with pytest.raises(ValueError, match="tensors\\[1\\]"):
        PolynomialMap((np.zeros(2), np.zeros((3, 2))))


def test_hessian_matches_finite_differences_of_the_jacobian(rng):
    poly = random_map(rng)
    y = rng.standard_normal((4, 3))
    h = 1e-6
    fd = np.stack([(poly.jacobian(y + h * e) - poly.jacobian(y - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(poly.hessian(y), fd, rtol=1e-6, atol=1e-6)
