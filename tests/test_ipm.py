"""The structured interior-point method against the generic conic formulation."""

import numpy as np
import pytest

from edlfunnel.funnel.ipm import RankOneSDP, independent_rows
from edlfunnel.funnel.sampling_sos import SampleSet
from edlfunnel.funnel.sdp import GramSDP
from edlfunnel.funnel.varieties import SphereProduct
from edlfunnel.plotting import stage_derivative
from edlfunnel.scenarios import dubins


def random_quartic(n_used, rng):
    """A random polynomial of degree 4 in the first ``n_used`` coordinates (not the slack)."""
    A = rng.standard_normal((n_used, n_used))
    c = rng.standard_normal(n_used)

    def g(points):
        y = points[:, :n_used]
        return np.einsum("mi,ij,mj->m", y, A, y) + 0.3 * (y @ c) ** 3 * y[:, 0]

    return g


@pytest.mark.parametrize("dims, slack", [((3,), None), ((3, 3), 5)])
def test_ipm_matches_clarabel(dims, slack, rng):
    variety = SphereProduct(dims)
    sample_set = SampleSet.draw(variety.sample, variety.n_coords, 2, "hermite", 1.5, rng, slack_index=slack)
    blocks = sample_set.basis_blocks(sample_set.samples)
    rows = independent_rows(blocks)
    g = random_quartic(variety.n_coords - (slack is not None), rng)
    values = g(sample_set.samples)
    fast = RankOneSDP([b[rows] for b in blocks], tol=1e-9).solve(values[rows])
    generic = GramSDP(np.concatenate(blocks, axis=1)).solve(values)
    assert fast.status in ("optimal", "optimal_inaccurate") and generic.status == "optimal"
    assert fast.beta == pytest.approx(generic.beta, rel=1e-6, abs=1e-7)
    # The identity beta - g = b'Qb holds at every sample, not only at the selected rows ...
    basis = np.concatenate(blocks, axis=1)
    residual = fast.beta - values - np.einsum("mi,ij,mj->m", basis, fast.gram, basis)
    assert np.max(np.abs(residual)) < 1e-6 * max(1.0, abs(fast.beta))
    assert np.linalg.eigvalsh(fast.gram)[0] > -1e-8
    # ... so beta bounds g on the whole variety.
    assert fast.beta >= g(variety.sample(50_000, rng)).max() - 1e-6


def test_independent_rows_count_is_the_hilbert_function(rng):
    variety = SphereProduct((3,))
    sample_set = SampleSet.draw(variety.sample, 3, 2, "monomial", 2.0, rng)
    assert len(independent_rows(sample_set.basis_blocks(sample_set.samples))) == variety.hilbert_function(4) == 25


def test_stage_derivative_of_small_deviations_is_the_linearised_quadratic_form():
    problem = dubins(n_knots=11)
    k = 4
    A, B, _ = problem.system.jacobians(problem.reference.x[k], problem.reference.u[k])
    closed = A - B @ problem.K[k]
    dt = problem.t[k + 1] - problem.t[k]
    M = 0.5 * (problem.P[k + 1] - problem.P[k]) / dt + 0.5 * (closed.T @ problem.P[k] + problem.P[k] @ closed)
    xbar = 1e-6 * np.random.default_rng(0).standard_normal((20, 3))
    np.testing.assert_allclose(stage_derivative(problem, k, xbar), np.einsum("mi,ij,mj->m", xbar, M, xbar), rtol=1e-4)
