"""Sum-of-squares decisions (edlfunnel.sos): known answers, including one that must fail."""

import numpy as np
import pytest
import sympy as sp

from edlfunnel import GramCertificate, sos_gram

x, y = sp.symbols("x y")
MOTZKIN = x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1


def test_parrilos_polynomial_is_sos_and_its_decomposition_reproduces_it(rng):
    """Must pass: Parrilo's (2000) example 2x⁴ + 2x³y − x²y² + 5y⁴ is SOS."""
    p = 2 * x**4 + 2 * x**3 * y - x**2 * y**2 + 5 * y**4
    certificate = sos_gram(p, [x, y])
    assert isinstance(certificate, GramCertificate)
    assert certificate.success and certificate.status == "optimal"
    assert certificate.monomials == [x**2, x * y, y**2]  # homogeneous: degree-2 monomials only
    assert certificate.eigenvalues.min() > -1e-9
    # z'Qz and the sum of squares both reproduce p, symbolically and at random points.
    z = sp.Matrix(certificate.monomials)
    gram_form = sp.expand((z.T * sp.Matrix(certificate.gram) * z)[0])
    difference = sp.Poly(sp.expand(gram_form - p), x, y)
    assert max(abs(float(c)) for c in difference.coeffs()) < 1e-7
    assert certificate.max_error(rng.standard_normal((200, 2))) < 1e-7 * 50


def test_motzkin_is_nonnegative_but_not_sos(rng):
    """Must fail: the Motzkin polynomial is nonnegative (AM-GM) but not a sum of squares."""
    points = rng.uniform(-2, 2, (20_000, 2))
    values = sp.lambdify((x, y), MOTZKIN)(points[:, 0], points[:, 1])
    assert values.min() >= 0.0  # AM-GM: nonnegative everywhere, zero at |x| = |y| = 1
    motzkin = sos_gram(MOTZKIN, [x, y])
    assert not motzkin.success and "infeasible" in motzkin.status
    with pytest.raises(ValueError, match="no Gram matrix"):
        motzkin.decomposition()
    with pytest.raises(ValueError, match="no Gram matrix"):
        motzkin.eigenvalues
    # No constant shift helps either (a known property of the Motzkin polynomial).
    assert not sos_gram(MOTZKIN + 100, [x, y]).success
    # ... but multiplied by x² + y² + 1 it is SOS.
    lifted = sos_gram((x**2 + y**2 + 1) * MOTZKIN, [x, y])
    assert lifted.success
    assert lifted.max_error(rng.uniform(-1.5, 1.5, (200, 2))) < 1e-4


def test_simple_cases_and_bad_input():
    assert sos_gram((x - 2 * y) ** 2 + 1, [x, y]).success
    assert not sos_gram(x**3 + y**4, [x, y]).success  # negative for x < 0, y = 0
    assert sos_gram(x**3 + 1, [x, y]).status == "odd degree"
    assert not sos_gram(x**2 - y**2, [x, y]).success
    with pytest.raises(ValueError, match="polynomial"):
        sos_gram(sp.sin(x), [x])
    with pytest.raises(ValueError, match="symbols other than"):
        sos_gram(x**2 + y**2, [x])


def test_a_multiplier_on_the_circle_makes_a_linear_function_sos():
    # sqrt(2) - x - y >= 0 on x² + y² = 1; lambda = 1/sqrt(2) certifies it, lambda = 0 cannot.
    circle = x**2 + y**2 - 1
    assert sos_gram(sp.sqrt(2) - x - y + circle / sp.sqrt(2), [x, y]).success
    assert not sos_gram(sp.sqrt(2) - x - y, [x, y]).success


def test_decomposition_drops_round_off_eigenvalues():
    certificate = sos_gram((x + y) ** 2, [x, y])  # rank one
    terms = certificate.decomposition()
    assert len(terms) == 1
    weight, square = terms[0]
    np.testing.assert_allclose(float(weight * sp.Poly(sp.expand(square**2), x, y).coeff_monomial(x * y)), 2.0,
                               rtol=1e-6)
