"""The generic sampled Gram SDP (edlfunnel.sampled.sdp) on one-dimensional known answers."""

import numpy as np
import pytest

from edlfunnel.sampled.sdp import GramSDP
from edlfunnel.polynomials import evaluate_basis


def _bound(values, samples, exponents):
    return GramSDP(evaluate_basis(samples, exponents, "monomial"), "upper").solve(values)


def test_the_lifted_ball_needs_the_slack_in_the_basis():
    # g(v) = 4v - v^2: max over the ball |v| <= 1 is 3 (at v = 1), over R it is 4 (at v = 2).
    # The samples (v, s) lie on the circle v^2 + s^2 = 1, whose projection on v is the ball.
    theta = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    samples = np.column_stack([np.cos(theta), np.sin(theta)])
    g = 4 * samples[:, 0] - samples[:, 0] ** 2
    with_s = _bound(g, samples, np.array([[0, 0], [1, 0], [0, 1]]))  # basis 1, v, s
    assert with_s.status == "optimal" and with_s.beta == pytest.approx(3.0, abs=1e-5)
    without_s = _bound(g, samples, np.array([[0, 0], [1, 0]]))  # basis 1, v
    assert without_s.beta == pytest.approx(4.0, abs=1e-5)
    # An affine g is unbounded on R: without s no finite beta is certified.
    affine = _bound(samples[:, 0], samples, np.array([[0, 0], [1, 0]]))
    assert np.isnan(affine.beta) and affine.status not in ("optimal", "optimal_inaccurate")
