"""Shape-optimised funnels: the max-det SDP against a generic solver, the exact image of a linear step, and Dubins.

Independent truths: cvxpy's log_det with Clarabel for the SDP, the image Φ F_k of an
ellipsoid under a linear step (computed here from the closed-loop step itself), and
Monte Carlo, the falsifier and a re-check on fresh samples for the nonlinear car.
"""

import dataclasses

import cvxpy as cp
import numpy as np
import pytest

import edlfunnel as ef
from edlfunnel.funnel import CertificateError, contact, radius_ratio
from edlfunnel.sampled.certificate import SampleSet, gram_form
from edlfunnel.sampled.ipm import MaxDetSDP
from edlfunnel.sampled.varieties import SphereProduct
from edlfunnel.trajectory import closed_loop_step


def quadratic_image_forms(points, linear, curvature):
    """G(y) = ½ a(y) a(y)ᵀ for a(y) = L y + ε (y_0 y, …): a degree-2 map of the sphere, shape (M, n, n)."""
    a = points @ linear.T + curvature * points[:, :1] * points
    return 0.5 * np.einsum("mi,mj->mij", a, a)


def test_max_det_sdp_matches_a_generic_conic_solver(rng):
    n = 3
    sample_set = SampleSet.draw(SphereProduct((n,)), 2, "hermite", 1.5, rng)
    blocks = sample_set.basis.evaluate(sample_set.samples)
    linear = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    forms = quadratic_image_forms(sample_set.samples, linear, 0.2)
    sdp = MaxDetSDP(blocks, tol=1e-8)
    fast = sdp.solve(forms)
    assert fast.status == "optimal"
    # The generic program gets the independent rows only (the others repeat them and
    # make its equality constraints rank deficient).

    X = cp.Variable((n, n), symmetric=True)
    grams = [cp.Variable((b.shape[1], b.shape[1]), symmetric=True) for b in blocks]
    identity = [cp.trace(forms[i] @ X) + sum(cp.quad_form(b[i], q) for b, q in zip(blocks, grams)) == 1
                for i in sdp.rows]
    generic = cp.Problem(cp.Maximize(cp.log_det(X)), identity + [q >> 0 for q in grams])
    generic.solve(solver="CLARABEL")
    assert generic.status == "optimal"
    assert np.linalg.slogdet(fast.shape)[1] == pytest.approx(generic.value, abs=1e-5)
    np.testing.assert_allclose(fast.shape, X.value, atol=1e-4)
    # Its identity holds at every sample with a PSD Gram, so 1 − ⟨G(y), X⟩ ≥ 0 on the whole sphere.
    residual = 1 - np.einsum("mij,ij->m", forms, fast.shape) - gram_form(blocks, fast.gram)
    assert np.max(np.abs(residual)) < 1e-7
    assert min(np.linalg.eigvalsh(q)[0] for q in fast.gram) > -1e-9
    fresh = SphereProduct((n,)).sample(50_000, rng)
    assert np.einsum("mij,ij->m", quadratic_image_forms(fresh, linear, 0.2), fast.shape).max() <= 1 + 1e-7


def test_max_det_sdp_warm_start_gives_the_same_shape(rng):
    n = 2
    sample_set = SampleSet.draw(SphereProduct((n,)), 2, "hermite", 1.5, rng)
    sdp = MaxDetSDP(sample_set.basis.evaluate(sample_set.samples), tol=1e-8)
    first = sdp.solve(quadratic_image_forms(sample_set.samples, np.eye(n), 0.1))
    nearby = quadratic_image_forms(sample_set.samples, np.diag([1.05, 0.95]), 0.12)
    cold, warm = sdp.solve(nearby), sdp.solve(nearby, start=first)
    np.testing.assert_allclose(warm.shape, cold.shape, rtol=1e-5, atol=1e-9)
    assert warm.iterations < cold.iterations


def step_matrix(problem, k):
    """Φ_k of a linear closed loop: the exact step applied to the unit vectors (minus the reference)."""
    n = problem.system.n
    basis = problem.reference.x[k] + np.eye(n)
    return (closed_loop_step(problem.system, problem.reference, problem.K, k, basis) - problem.reference.x[k + 1]).T


@pytest.mark.parametrize("seed", [0, 3])
def test_linear_steps_give_the_exact_image_of_every_slice(seed):
    problem = ef.scenarios.random_linear(seed=seed, n=3, n_knots=8)
    funnel = ef.sampling_sos(problem, shapes="optimized", seed=seed)
    assert funnel.certified and funnel.guarantee == "exact step"
    shape = problem.initial_set.matrix
    for k in range(problem.n_knots - 1):
        step = np.linalg.inv(step_matrix(problem, k))
        shape = step.T @ shape @ step  # F_{k+1} = Φ_k F_k exactly
        np.testing.assert_allclose(funnel.P[k + 1] / funnel.rho[k + 1], shape, rtol=1e-5, atol=1e-8 * np.abs(shape).max())
    assert funnel.diagnostics["remainder"][1:].abs().max() < 1e-12  # the order captures a linear step exactly


@pytest.mark.parametrize("wrap_steps", [1, 5])
def test_a_disturbed_funnel_holds_every_disturbance_it_claims(wrap_steps, rng):
    # Each slice must hold the image of its window's anchor slice under any w ∈ W held over
    # the window; with wrap_steps=1 that is a new w at every knot.
    problem = ef.scenarios.drag_cart(n_knots=11, horizon=1.0)
    funnel = ef.sampling_sos(problem, shapes="optimized", wrap_steps=wrap_steps)
    assert funnel.certified
    assert ("held over windows" in funnel.message) == (wrap_steps > 1)
    for anchor in range(0, problem.n_knots - 1, wrap_steps):
        slice_ = funnel.slice(anchor)
        x = np.concatenate([slice_.sample_boundary(400, rng), slice_.sample_interior(400, rng)])
        w = np.concatenate([problem.disturbance_set.sample_boundary(400, rng)] * 2)
        for k in range(anchor, min(anchor + wrap_steps, problem.n_knots - 1)):
            x = closed_loop_step(problem.system, problem.reference, problem.K, k, x, w)
            assert funnel.contains(k + 1, x).all()


@pytest.fixture(scope="module")
def dubins_funnels():
    problem = ef.scenarios.dubins()
    return problem, ef.sampling_sos(problem, shapes="optimized"), ef.sampling_sos(problem)


def test_the_shape_optimized_dubins_funnel_is_certified_and_re_checks(dubins_funnels):
    problem, optimized, _ = dubins_funnels
    assert optimized.certified and optimized.guarantee == "exact step"
    assert {c.anchor for c in optimized.certificates} == set(range(0, problem.n_knots - 1, 30))
    assert ef.verify(optimized).success
    # A certificate that claims a smaller image than it proved is caught.
    certificates = list(optimized.certificates)
    certificates[10] = dataclasses.replace(certificates[10], shape=1.5 * certificates[10].shape)
    with pytest.raises(ValueError, match="step 10 -> 11: the certificate itself changed"):
        dataclasses.replace(optimized, certificates=tuple(certificates))  # the Funnel refuses the claim
    tampered = dataclasses.replace(optimized, certificates=tuple(certificates), certified=False, guarantee="none")
    assert not ef.verify(tampered).success


def test_the_shape_optimized_dubins_funnel_holds_the_exact_closed_loop(dubins_funnels):
    problem, optimized, _ = dubins_funnels
    simulated = ef.monte_carlo(problem, n_trajectories=3000, seed=4)
    assert contact(optimized, simulated.trajectories).max() <= 1 + 1e-9
    verdict = ef.falsify(problem, optimized, condition="exact step", n_starts=4, pool=200, iterations=10, seed=2)
    assert verdict.max_margin <= 0


def test_optimized_shapes_are_much_tighter_than_fixed_ones(dubins_funnels):
    problem, optimized, fixed = dubins_funnels
    simulated = ef.monte_carlo(problem, n_trajectories=2000, seed=4).trajectories
    knots = [20, 40, 60]
    ratios = {name: radius_ratio(funnel, simulated, every=20)[knots]
              for name, funnel in (("optimized", optimized), ("fixed", fixed))}
    assert np.all(ratios["optimized"] >= 1.0)  # no ellipsoid holding the samples is smaller than theirs
    assert np.all(ratios["optimized"] < 2.5)
    assert np.all(ratios["fixed"] > 5 * ratios["optimized"])
    assert optimized.log_volume()[-1] < fixed.log_volume()[-1] - 3 * problem.system.n


def test_shape_options_that_cannot_combine_are_refused():
    problem = ef.scenarios.dubins(n_knots=6)
    for overrides, name in ((dict(direction="backward"), "direction"), (dict(stage="paper"), "stage"),
                            (dict(solver="CLARABEL"), "solver")):
        with pytest.raises((ValueError, TypeError), match=name):
            ef.sampling_sos(problem, shapes="optimized", **overrides)
    with pytest.raises(ValueError, match="wrap_steps"):
        ef.sampling_sos(problem, wrap_steps=5)  # only shape-optimised funnels wrap several steps
    with pytest.raises(ValueError, match="shapes"):
        ef.sampling_sos(problem, shapes="round")


def test_a_slice_too_large_for_its_taylor_model_is_refused_with_its_knot():
    problem = ef.scenarios.dubins(n_knots=21, initial_deviation=(1.5, 1.5, 1.5))
    with pytest.raises(CertificateError, match=r"step \d+ -> \d+"):
        ef.sampling_sos(problem, shapes="optimized")


def test_a_window_longer_than_the_funnel_is_refused_when_the_options_are_resolved():
    # wrap_steps=100 on a 5-knot problem used to end in "max-det SDP failed (infeasible_start)".
    problem = ef.scenarios.dubins(n_knots=5)
    with pytest.raises(ValueError, match=r"wrap_steps=100 exceeds the 4 steps of this problem \(5 knots\)"):
        ef.sampling_sos(problem, shapes="optimized", wrap_steps=100)
    assert ef.funnel.SamplingSOSOptions(shapes="optimized").resolved(problem).wrap_steps == 4


def test_a_step_too_long_for_the_model_says_so_instead_of_infeasible_start():
    # 1.5 s steps of the Dubins car: the order-4 image of the slice is no ellipsoid at all.
    with pytest.raises(CertificateError, match=r"step 1 -> 2: the max-det SDP has no interior starting point "
                                               r"\(status infeasible_start\): the order-4 model.*try shorter steps"):
        ef.sampling_sos(ef.scenarios.dubins(n_knots=5), shapes="optimized")


def test_a_remainder_failure_names_the_order_and_what_to_try():
    # Coarse knots and a large initial set: the window of all 20 steps is too long there;
    # shorter ones certify.
    problem = ef.scenarios.dubins(n_knots=21, initial_deviation=(0.6,) * 3)
    with pytest.raises(CertificateError, match=r"step 12 -> 13: the remainder bound adds .* the order-4 Taylor "
                                               r"model describes the step; try .*shorter windows \(wrap_steps < 20\)"):
        ef.sampling_sos(problem, shapes="optimized")
    assert ef.sampling_sos(problem, shapes="optimized", wrap_steps=10).certified


def test_a_step_that_fails_its_check_is_flagged_at_its_step():
    # The fresh-sample check accepts a residual up to tol: set between the largest residual
    # of a free run and the next largest (no re-solve: max_rounds=0), it fails exactly the
    # step with the largest one, and the steps before it are unchanged.
    problem = ef.scenarios.dubins(n_knots=11)
    free = ef.sampling_sos(problem, shapes="optimized", max_rounds=0)
    assert free.certified
    residuals = free.diagnostics["residual_max"].to_numpy()[:-1]
    k = int(np.argmax(residuals))
    tol = float(np.sqrt(residuals[k] * np.max(np.delete(residuals, k))))
    flagged = ef.sampling_sos(problem, shapes="optimized", max_rounds=0, tol=tol, on_failure="flag")
    assert not flagged.success and not flagged.certified and flagged.guarantee == "exact step"
    assert np.flatnonzero(~flagged.diagnostics["checked"].to_numpy(dtype=bool)).tolist() == [k]
    assert (f"1 step(s) failed their check (first: step {k} -> {k + 1}: certificate not verified (status optimal, "
            f"fresh-sample residual {residuals[k]:.3g} > tol {tol:g}") in flagged.message
    assert flagged.diagnostics["residual_max"].iloc[k] == residuals[k]
    np.testing.assert_array_equal(flagged.rho[: k + 1], free.rho[: k + 1])
    np.testing.assert_array_equal(flagged.P[: k + 1], free.P[: k + 1])
    # The default raises at that step, and hands back the certified steps before it.
    with pytest.raises(CertificateError, match=rf"^step {k} -> {k + 1}: certificate not verified") as failure:
        ef.sampling_sos(problem, shapes="optimized", max_rounds=0, tol=tol)
    assert failure.value.knot == k
    done = failure.value.funnel
    assert done.certified and done.n_knots == k + 1
    np.testing.assert_array_equal(done.rho, free.rho[: k + 1])
    np.testing.assert_array_equal(done.P, free.P[: k + 1])


def test_shape_certificates_link_the_funnels_own_levels(dubins_funnels):
    # level_from / level_to mean the same in every funnel: the levels of the two slices the
    # step links; λ, the level in the certificate's own frame, is kept as image_level.
    _, optimized, _ = dubins_funnels
    for certificate in optimized.certificates:
        anchor = certificate.knot if certificate.anchor is None else certificate.anchor
        assert certificate.level_from == optimized.rho[anchor]
        assert certificate.level_to == optimized.rho[certificate.knot + 1]
        # S_{k+1} = A⁻ᵀ P̃ A⁻¹ / λ: the next slice is the certified set mapped back at level 1,
        # so λ ≥ 1 + the model's certified bound (the identity is written at level 1).
        assert certificate.image_level >= 1.0 + certificate.residual_bound - 1e-12
    tampered = list(optimized.certificates)
    tampered[3] = dataclasses.replace(tampered[3], level_to=0.5 * tampered[3].level_to)
    with pytest.raises(ValueError, match=r"step 3 -> 4: the certificate was computed for rho\[4\]"):
        dataclasses.replace(optimized, certificates=tuple(tampered))


def test_equivalent_radius_compares_funnels_of_different_shapes(dubins_funnels):
    _, optimized, fixed = dubins_funnels
    for funnel in (fixed, optimized):
        n = funnel.P.shape[1]
        # the volume of {½ x̄ᵀ P x̄ ≤ ρ} is that of the unit ball times Π √(2ρ/λ_i(P))
        semi_axes = np.sqrt(2.0 * funnel.rho[:, None] / np.linalg.eigvalsh(funnel.P))
        np.testing.assert_allclose(funnel.equivalent_radius(), semi_axes.prod(axis=1) ** (1.0 / n), rtol=1e-10)
    # optimised shapes are tighter: smaller slices by volume at every knot after the first
    assert np.all(optimized.equivalent_radius()[1:] < fixed.equivalent_radius()[1:])


def test_verify_reports_shape_steps_in_the_funnels_own_levels(dubins_funnels):
    _, optimized, _ = dubins_funnels
    frame = ef.verify(optimized).frame
    np.testing.assert_array_equal(frame["level"], optimized.rho[1:])
    np.testing.assert_allclose(frame["rechecked"] / frame["level"] - 1.0, frame["margin"], rtol=0, atol=1e-15)
    # The slice holds the certified image, so the smallest level that does is at most ρ_{k+1},
    # and (the solver's own slice being that image) within round-off of it.
    assert (frame["margin"] <= 1e-9).all() and (frame["margin"] >= -1e-6).all()
