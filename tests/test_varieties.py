"""Sphere products: Hilbert functions, evaluation spectra and vanishing polynomials against closed forms."""

import math

import numpy as np
import sympy as sp

from edlfunnel.sampled import SphereProduct, sphere_hilbert_function


def test_hilbert_function_matches_the_closed_form_and_the_standard_monomials():
    for n in (2, 3, 4):
        for m in (2, 3, 4):
            numeric = SphereProduct((n,)).hilbert_function(m)
            assert numeric == sphere_hilbert_function(n, m)
            # Independent count: standard monomials (first exponent at most 1) of degree <= m.
            assert numeric == SphereProduct((n,)).standard_exponents(m).shape[0]
    # The circle: 2m + 1 trigonometric functions of degree <= m.
    assert [SphereProduct((2,)).hilbert_function(m) for m in (2, 3, 4)] == [5, 7, 9]


def test_singular_values_show_the_rank_gap():
    singular = SphereProduct((3,)).singular_values(4)
    assert singular.shape == (math.comb(7, 4),)
    assert np.all(np.diff(singular) <= 0) and singular[0] == 1.0
    assert np.sum(singular > 1e-9) == 25  # HF of S^2 at degree 4
    assert singular[24] > 1e-6 and singular[25] < 1e-11


def test_vanishing_polynomials_of_a_sphere_product():
    polys = SphereProduct((2, 2)).vanishing_polynomials(2, names=["a", "b", "c", "d"])
    a, b, c, d = sp.symbols("a b c d")
    assert {sp.expand(p) for p in polys} == {a**2 + b**2 - 1, c**2 + d**2 - 1}
