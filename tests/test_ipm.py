"""The structured interior-point method against the generic conic formulation, and SDPs that must fail."""

import numpy as np
import pytest

from edlfunnel.sampled.certificate import SampleSet, gram_form
from edlfunnel.sampled.ipm import MaxDetSDP, RankOneSDP
from edlfunnel.sampled.sdp import GramSDP, independent_rows
from edlfunnel.sampled.varieties import SphereProduct
from edlfunnel.polynomials import evaluate_basis, monomial_exponents


def random_quartic(columns, rng):
    """A random polynomial of degree 4 in the given coordinates (never a slack)."""
    columns = list(columns)
    A = rng.standard_normal((len(columns), len(columns)))
    c = rng.standard_normal(len(columns))

    def g(points):
        y = points[:, columns]
        return np.einsum("mi,ij,mj->m", y, A, y) + 0.3 * (y @ c) ** 3 * y[:, 0]

    return g


@pytest.mark.parametrize("dims, slacks", [((3,), ()), ((3, 3), (5,)), ((4, 3), (3, 6))])
def test_ipm_matches_clarabel(dims, slacks, rng):
    variety = SphereProduct(dims)
    sample_set = SampleSet.draw(variety, 2, "hermite", 1.5, rng, slack_indices=slacks)
    blocks = sample_set.basis.evaluate(sample_set.samples)
    g = random_quartic([i for i in range(variety.n_coords) if i not in slacks], rng)
    values = g(sample_set.samples)
    fast = RankOneSDP(blocks, tol=1e-9).solve(values)
    generic = GramSDP(blocks).solve(values)
    assert fast.status in ("optimal", "optimal_inaccurate") and generic.status == "optimal"
    assert fast.beta == pytest.approx(generic.beta, rel=1e-6, abs=1e-7)
    # The identity beta - g = b'Qb holds at every sample, not only at the selected rows ...
    residual = fast.beta - values - gram_form(blocks, fast.gram)
    assert np.max(np.abs(residual)) < 1e-6 * max(1.0, abs(fast.beta))
    assert min(np.linalg.eigvalsh(q)[0] for q in fast.gram) > -1e-8
    # ... so beta bounds g on the whole variety.
    assert fast.beta >= g(variety.sample(50_000, rng)).max() - 1e-6


def test_independent_rows_count_is_the_hilbert_function(rng):
    variety = SphereProduct((3,))
    sample_set = SampleSet.draw(variety, 2, "monomial", 2.0, rng)
    assert len(independent_rows(sample_set.basis.evaluate(sample_set.samples))) == variety.hilbert_function(4) == 25


def motzkin(points):
    """The Motzkin form x⁴y² + x²y⁴ − 3x²y²z² + z⁶: nonnegative, and not a sum of squares."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 * z**2 + z**6


@pytest.mark.parametrize("make", [lambda blocks: RankOneSDP(blocks, tol=1e-10), lambda blocks: GramSDP(blocks)])
def test_the_motzkin_form_cannot_be_certified_at_degree_six(make, rng):
    # On the sphere, max(−M) = 0 (at |x| = |y| = |z|). With a Gram basis of degree 3 the
    # best certified bound stays above it (the form is not SOS, and on the sphere a degree-6
    # identity is one of forms); with degree 4, (x² + y² + z²) M is SOS and the bound is 0.
    variety = SphereProduct((3,))
    for degree, expected in ((3, 0.0045964), (4, 0.0)):
        sample_set = SampleSet.draw(variety, degree, "monomial", 2.0, rng)
        blocks = sample_set.basis.evaluate(sample_set.samples)
        solution = make(blocks).solve(-motzkin(sample_set.samples))
        assert solution.beta == pytest.approx(expected, abs=5e-6)
    assert np.max(-motzkin(variety.sample(100_000, rng))) <= 0.0


@pytest.mark.parametrize("make", [lambda blocks: RankOneSDP(blocks, tol=1e-9), lambda blocks: GramSDP(blocks)])
def test_a_sum_of_squares_is_certified_at_its_true_bound(make, rng):
    # (x^2 - 1)^2 + (x y)^2 >= 0 with equality at x = ±1, y = 0: the bound of -p is 0.
    points = rng.uniform(-2, 2, (200, 2))
    p = (points[:, 0] ** 2 - 1) ** 2 + (points[:, 0] * points[:, 1]) ** 2
    blocks = [evaluate_basis(points, monomial_exponents(2, 2), "monomial")]
    assert make(blocks).solve(-p).beta == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("solver", [RankOneSDP, MaxDetSDP])
def test_bad_options_are_named(solver):
    blocks = [np.eye(3)]
    with pytest.raises(ValueError, match="max_iter"):
        solver(blocks, max_iter=0)
    with pytest.raises(ValueError, match="tol"):
        solver(blocks, tol=-1.0)


@pytest.mark.parametrize("solver", [RankOneSDP, MaxDetSDP])
def test_both_solvers_restrict_the_blocks_to_the_imposed_rows(solver, rng):
    points = rng.standard_normal((12, 2))
    blocks = [evaluate_basis(points, monomial_exponents(2, 1), "monomial"), points[:, :1] ** 2]
    rows = np.array([0, 3, 5, 7])
    program = solver(np.asarray(blocks[0]), rows=rows)
    np.testing.assert_array_equal(program.blocks[0], blocks[0][rows])
    program = solver(blocks)
    np.testing.assert_array_equal(program.rows, independent_rows(blocks))
    assert program.sizes == [3, 1] and program.gram_size == 4 and program.rank == program.rows.size
