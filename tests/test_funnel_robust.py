"""Disturbances, backward funnels, the discrete stage and the falsifier."""

import dataclasses

import numpy as np
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel.funnel.disturbances import newton_critical_points, paper_disturbance_samples
from edlfunnel.funnel.stage import DiscreteStage, PaperStage
from edlfunnel.sampled.varieties import FunnelVariety
from edlfunnel.trajectory import closed_loop_step


@pytest.fixture(scope="module")
def nonlinear_in_w():
    """A damped oscillator whose damping and stiffness depend nonlinearly on w."""
    x, v, u, w = sp.symbols("x v u w")
    system = ef.System.from_sympy([x, v], [u], [v, -(1 + 0.5 * w + 0.8 * w**2) * x - 0.4 * sp.exp(w) * v + u], [w])
    t = np.linspace(0.0, 2.0, 21)
    reference = ef.rollout(system, np.array([1.0, 0.0]), t, np.zeros((21, 1)))
    P, K = ef.tvlqr(system, reference, np.eye(2), np.eye(1), np.eye(2))
    return ef.FunnelProblem(system, reference, P, K, ef.Ellipsoid(2 / 0.05**2 * np.eye(2)),
                            ef.Ellipsoid(2 / 0.3**2 * np.eye(1)))


def test_newton_roots_are_critical_points(nonlinear_in_w):
    stage = PaperStage(nonlinear_in_w, 5, 3)
    rho = nonlinear_in_w.initial_rho()
    points, report = paper_disturbance_samples(stage, rho, 60, np.random.default_rng(1))
    assert not report.affine and report.inside > 0
    roots = points[60:]  # after the boundary samples
    g = lambda y: stage.values(y[:, :2], y[:, 2:], rho)  # noqa: E731
    derivative = ef.funnel.finite_difference_gradient(g, roots, columns=[2])[:, 0]
    scale = np.max(np.abs(g(roots)))
    assert np.max(np.abs(derivative)) < 1e-6 * scale
    assert np.all(np.abs(roots[:, -1]) <= 1.0)


def test_newton_converges_on_a_quadratic():
    # d/dv of -(v - c)^2 / 2 is zero at v = c: one Newton step from anywhere.
    c = np.array([[0.3, -0.2]])

    def gradient(y):
        v = y[:, 1:]
        return -(v - c), -np.broadcast_to(np.eye(2), (y.shape[0], 2, 2))

    v, converged = newton_critical_points(gradient, np.zeros((5, 1)), np.random.default_rng(0).standard_normal((5, 2)))
    assert converged.all()
    np.testing.assert_allclose(v, np.repeat(c, 5, axis=0), atol=1e-12)


def test_lifted_funnel_is_never_below_the_falsifier(nonlinear_in_w):
    funnel = ef.sampling_sos(nonlinear_in_w, stage="paper")
    assert funnel.success and funnel.guarantee == "first-order condition"
    verdict = ef.falsify(nonlinear_in_w, funnel, condition="first-order condition", dynamics="taylor",
                         n_starts=16, pool=500)
    assert verdict.max_margin <= 1e-9
    # The search is not idle: it gets close to the certified level.
    assert verdict.frame["margin"].max() > -1e-3
    exact = ef.sampling_sos(nonlinear_in_w)
    assert exact.certified
    assert ef.falsify(nonlinear_in_w, exact, condition="exact step", n_starts=16, pool=500).max_margin <= 0


def test_paper_route_certifies_or_says_it_cannot(nonlinear_in_w):
    # The paper's disturbance sampling (boundary samples plus Newton roots of dg/dw, seed 0)
    # certifies the first five steps of this system and fails its a-posteriori check at a
    # later one on the full horizon: each outcome is asserted on its own case.
    short = dataclasses.replace(nonlinear_in_w, reference=ef.Trajectory(*(a[:6] for a in (
        nonlinear_in_w.reference.t, nonlinear_in_w.reference.x, nonlinear_in_w.reference.u))),
        P=nonlinear_in_w.P[:6], K=nonlinear_in_w.K[:6])
    funnel = ef.sampling_sos(short, stage="paper", disturbance_sampling="paper", seed=0)
    assert funnel.success and funnel.guarantee == "first-order condition"
    assert funnel.diagnostics["checked"].all()
    verdict = ef.falsify(short, funnel, condition="first-order condition", dynamics="taylor",
                         n_starts=16, pool=500)
    assert verdict.max_margin <= 1e-9
    # Both routes certify the same stage condition, and the lifted one is tight (its
    # falsifier margin is -3e-9), so the paper route's levels can only be at or above it.
    # (They are above it from step 2 on, by 19-45 % with this seed: the union of samples
    # is a looser certificate, not a wrong one.)
    lifted = ef.sampling_sos(short, stage="paper", seed=0)
    assert np.all(funnel.rho >= lifted.rho * (1 - 1e-6))
    np.testing.assert_allclose(funnel.rho[:2], lifted.rho[:2], rtol=1e-5)
    with pytest.raises(ef.CertificateError, match="certificate not verified") as failure:
        ef.sampling_sos(nonlinear_in_w, stage="paper", disturbance_sampling="paper", seed=0)
    assert failure.value.knot is not None and 5 <= failure.value.knot < nonlinear_in_w.n_knots - 1


@pytest.mark.parametrize("seed", [2, 3])
def test_paper_route_refuses_the_step_whose_check_samples_cannot_span_the_residual(nonlinear_in_w, seed):
    # Each draw of the paper's sampled variety has its own Newton roots. With seeds 2 and 3
    # steps 0 and 1 find no critical disturbance inside W (the variety is S^1 x ∂W), step 2
    # finds some, and its fresh samples then do not span the residual's 25 monomials of
    # degree 4: no bound at all, so the step raises (seed 2 at step 6 once raised a bare
    # ValueError) naming its knot, and on_failure="flag" cannot keep a level for it either.
    options = dict(stage="paper", disturbance_sampling="paper", seed=seed)
    message = r"^step 2 -> 3: the fresh samples cannot check the residual: 25 monomials are not independent"
    for on_failure in ("raise", "flag"):
        with pytest.raises(ef.CertificateError, match=message) as failure:
            ef.sampling_sos(nonlinear_in_w, on_failure=on_failure, **options)
        assert failure.value.knot == 2
    done = failure.value.funnel
    assert done.n_knots == 3 and done.success and done.guarantee == "first-order condition"
    roots = done.diagnostics["roots_inside"]
    assert roots.iloc[0] == 0 and roots.iloc[1] > 0
    # The steps before it are those of a run that stops there (the same draws, in order).
    np.testing.assert_array_equal(done.rho, ef.sampling_sos(nonlinear_in_w.segment(0, 3), **options).rho)


@pytest.mark.slow  # 6-8 s: 20 steps of Newton root finding
def test_paper_route_certifies_every_step_with_seed_1(nonlinear_in_w):
    # With seed 1 every step's draw spans its residual and passes its check, on the full horizon.
    funnel = ef.sampling_sos(nonlinear_in_w, stage="paper", disturbance_sampling="paper", seed=1)
    assert funnel.success and funnel.guarantee == "first-order condition" and not funnel.certified
    assert funnel.diagnostics["checked"].iloc[:-1].all() and (funnel.diagnostics["roots_inside"].iloc[:-1] >= 0).all()
    # What it certifies holds: no point of a slice breaks the Taylor model's stage condition.
    verdict = ef.falsify(nonlinear_in_w, funnel, condition="first-order condition", dynamics="taylor",
                         n_starts=8, pool=200)
    assert verdict.max_margin <= 1e-9


def test_lifted_and_paper_disturbance_sampling_agree_for_additive_wind():
    problem = ef.scenarios.dubins(n_knots=21, wind=0.01)
    lifted = ef.sampling_sos(problem, stage="paper", disturbance_sampling="lifted")
    paper = ef.sampling_sos(problem, stage="paper", disturbance_sampling="paper")
    assert lifted.success and paper.success
    # Two different SDPs, each rounded up per step by its own residual bound (~1e-6).
    np.testing.assert_allclose(lifted.rho, paper.rho, rtol=1e-4)
    # Additive wind: the stage is affine in w, there are no interior critical points.
    assert (paper.diagnostics["affine_in_w"].iloc[:-1] == 1).all()


def test_monte_carlo_stays_inside_the_disturbed_funnel(nonlinear_in_w):
    funnel = ef.sampling_sos(nonlinear_in_w)
    assert funnel.certified
    mc = ef.monte_carlo(nonlinear_in_w, n_trajectories=10_000, seed=2)
    assert np.all(mc.rho <= funnel.rho * (1 + 1e-12))  # round-off of samples on the boundary of S_1


@pytest.mark.parametrize("remainder", [False, True])
def test_backward_funnel_is_consistent_with_the_forward_one(remainder):
    problem = ef.scenarios.dubins(n_knots=21)
    forward = ef.sampling_sos(problem, remainder=remainder)
    backward = ef.sampling_sos(problem, direction="backward", goal=forward.rho[-1], backward_rtol=1e-5,
                               remainder=remainder)
    # (Not `certified`: its first level recovers the forward one only to the bisection
    # tolerance, so the initial set may stick out of the first slice by 1e-5.)
    assert backward.success and backward.guarantee == ("exact step" if remainder else "Taylor model")
    # Backward from the forward end point nearly recovers the forward funnel: up to the
    # bisection tolerance per step, and, with the remainder, forward levels computed from
    # Taylor models evaluated a little above their level (their interval bounds are
    # then conservative), so the backward levels are at least the forward ones.
    np.testing.assert_allclose(backward.rho, forward.rho, rtol=21 * 1e-5 + (2e-3 if remainder else 1e-6))
    assert np.all(backward.rho >= forward.rho * (1 - 21 * 1e-5 - 1e-6))
    # And a forward funnel started at the backward first level stays inside the backward one
    # (up to the conservativeness of the forward remainder bounds when they are on).
    again = ef.sampling_sos(problem, initial_level=backward.rho[0], remainder=remainder)
    assert np.all(again.rho <= backward.rho * (1 + (1e-5 if remainder else 1e-9)))
    assert ef.verify(backward).success


def test_backward_goal_as_an_ellipsoid():
    problem = ef.scenarios.dubins(n_knots=6)
    goal = ef.Ellipsoid(2 / 0.05**2 * np.eye(3))
    funnel = ef.sampling_sos(problem, direction="backward", goal=goal)
    # The last slice is the largest one inside the goal: its worst point touches it.
    worst = funnel.slice(-1).sample_boundary(20_000, 0) - problem.reference.x[-1]
    assert goal.value(worst).max() == pytest.approx(1.0, rel=1e-3)
    with pytest.raises(ValueError, match="goal"):
        ef.sampling_sos(problem, direction="backward")


def test_discrete_stage_matches_an_exact_rk4_step(nonlinear_in_w):
    # For small deviations the Taylor-expanded RK4 map agrees with the simulated step to order r + 1.
    stage = DiscreteStage(nonlinear_in_w, 3, 3, remainder=False)
    rho = 1e-4
    y = FunnelVariety(2, 1).sample(50, 0)
    z, v = y[:, :2], 1e-2 * y[:, 2:3]  # small disturbances too, so the truncation error is of order 4 in both
    xbar, w = stage.physical(z, v, rho)
    ref = nonlinear_in_w.reference
    after = closed_loop_step(nonlinear_in_w.system, ref, nonlinear_in_w.K, 3, ref.x[3] + xbar, w) - ref.x[4]
    exact = 0.5 * np.einsum("mi,ij,mj->m", after, nonlinear_in_w.P[4], after) / rho
    np.testing.assert_allclose(stage.values(z, v, rho), exact, rtol=1e-6)


def test_paper_stage_is_first_order_and_the_discrete_one_is_not():
    problem = ef.scenarios.dubins(n_knots=31)
    paper = ef.sampling_sos(problem, stage="paper")
    discrete = ef.sampling_sos(problem)
    kwargs = dict(condition="exact step", n_starts=8, pool=300, iterations=30)
    assert ef.falsify(problem, paper, **kwargs).max_margin > 1e-3  # the exact flow leaves the paper's funnel
    assert ef.falsify(problem, discrete, **kwargs).max_margin <= 0.0


def test_falsifier_finds_a_deliberately_wrong_funnel():
    problem = ef.scenarios.dubins(n_knots=11)
    funnel = ef.sampling_sos(problem, stage="paper")
    wrong = dataclasses.replace(funnel, rho=funnel.rho * np.r_[1.0, np.full(10, 0.98)], guarantee="none")
    assert not ef.falsify(problem, wrong, condition="first-order condition", dynamics="taylor").success
    exact = ef.sampling_sos(problem, order=3, stage="discrete", n_samples=None)
    shrunk = dataclasses.replace(exact, rho=exact.rho * np.r_[1.0, np.full(10, 0.97)], certified=False,
                                 guarantee="none")  # a variant claims nothing (the Funnel refuses otherwise)
    verdict = ef.falsify(problem, shrunk, condition="exact step")
    assert not verdict.success
    assert not ef.verify(shrunk).success  # the stored certificates no longer support these levels


def test_discrete_falsifier_finds_shrunk_levels_and_not_the_certified_ones():
    # stage="discrete" without the remainder certifies V_{k+1} of the Taylor-expanded RK4
    # step, which is exactly what condition="Taylor model" evaluates (same order).
    problem = ef.scenarios.dubins(n_knots=11)
    funnel = ef.sampling_sos(problem, stage="discrete", order=3, remainder=False)
    assert funnel.success and funnel.guarantee == "Taylor model"
    verdict = ef.falsify(problem, funnel, condition="Taylor model", order=3)
    assert verdict.success and verdict.max_margin <= 1e-9
    assert verdict.frame["margin"].min() > -1e-4  # the search reaches every certified level
    # Every step's ratio ρ_{k+1}/ρ_k cut by 3 %: each step now fails by about 3 %.
    shrunk = dataclasses.replace(funnel, rho=funnel.rho * 0.97 ** np.arange(funnel.n_knots), guarantee="none")
    verdict = ef.falsify(problem, shrunk, condition="Taylor model", order=3)
    margins = verdict.frame["margin"].to_numpy()
    assert not verdict.success and np.all(margins > 0.015) and np.all(margins < 0.05), margins
    # It takes the search: the single best point of a one-point pool finds none of them.
    blind = ef.falsify(problem, shrunk, condition="Taylor model", order=3, n_starts=1, pool=1, iterations=0)
    assert blind.success


def test_options_are_validated():
    problem = ef.scenarios.dubins(n_knots=6, wind=0.01)
    with pytest.raises(ValueError, match="disturbance_sampling"):
        ef.sampling_sos(problem, disturbance_sampling="exact")
    with pytest.raises(ValueError, match="needs stage='paper'"):
        ef.sampling_sos(problem, stage="discrete", disturbance_sampling="paper")
    with pytest.raises(ValueError, match="remainder bounds are for stage='discrete'"):
        ef.sampling_sos(problem, stage="paper", remainder=True)
    with pytest.raises(ValueError, match="condition"):
        ef.falsify(problem, ef.sampling_sos(problem, stage="paper"), condition="energy")


@pytest.mark.parametrize("old, new", [("stage", "first-order condition"), ("discrete", "Taylor model"),
                                      ("flow", "exact step")])
def test_the_falsifier_refuses_its_old_condition_names_and_names_the_new_one(old, new):
    problem = ef.scenarios.dubins(n_knots=4)
    funnel = ef.linear_ellipsoid(problem)
    with pytest.raises(ValueError, match=f"condition {old!r} is now called {new!r}"):
        ef.falsify(problem, funnel, condition=old)
    assert ef.falsify.__kwdefaults__["condition"] in ef.funnel.falsifier.CONDITIONS


def test_the_falsifier_tests_a_funnel_against_its_own_guarantee():
    # The conditions are named as the guarantees, so a funnel's own label selects its test.
    problem = ef.scenarios.dubins(n_knots=11)
    funnel = ef.sampling_sos(problem, order=3)
    assert funnel.guarantee == "exact step"
    verdict = ef.falsify(problem, funnel, condition=funnel.guarantee, n_starts=4, pool=200, iterations=10)
    assert verdict.condition == "exact step" and verdict.success and verdict.max_margin <= 0.0
    assert set(ef.funnel.falsifier.CONDITIONS) == set(ef.funnel.GUARANTEES) - {"none"}


@pytest.fixture(scope="module")
def backward_dubins():
    problem = ef.scenarios.dubins(n_knots=11)
    return problem, ef.sampling_sos(problem, direction="backward", goal=0.0144)


def test_falsifier_checks_every_step_of_a_backward_funnel_and_finds_nothing(backward_dubins):
    problem, backward = backward_dubins
    assert backward.success and backward.guarantee == "exact step" and backward.options.direction == "backward"
    verdict = ef.falsify(problem, backward, condition="exact step")
    assert verdict.frame["knot"].tolist() == list(range(10))  # every step k -> k + 1
    np.testing.assert_array_equal(verdict.frame["rho_next"], backward.rho[1:])
    assert verdict.success and verdict.max_margin <= 0.0
    # The search is not idle: it comes within 0.2 % of every certified level.
    assert verdict.frame["margin"].min() > -2e-3


def test_falsifier_finds_the_one_shrunk_slice_of_a_backward_funnel(backward_dubins):
    problem, backward = backward_dubins
    honest = ef.falsify(problem, backward, condition="exact step")
    factor = np.ones(11)
    factor[5] = 0.97  # slice 5 shrunk by 3 %: step 4 -> 5 now lands outside it
    shrunk = dataclasses.replace(backward, rho=backward.rho * factor, certified=False, guarantee="none")
    verdict = ef.falsify(problem, shrunk, condition="exact step")
    margins = verdict.frame["margin"].to_numpy()
    assert not verdict.success and np.flatnonzero(margins > 0).tolist() == [4]
    # Step 4's worst state is the same one (the search does not look at rho_5), now measured
    # against the smaller level; step 5 starts from a smaller slice and keeps its room.
    assert verdict.frame["worst"].iloc[4] == honest.frame["worst"].iloc[4]
    np.testing.assert_allclose(margins[4], (1.0 + honest.frame["margin"].iloc[4]) / 0.97 - 1.0, rtol=1e-12)
    assert margins[5] < honest.frame["margin"].iloc[5] <= 0.0
    assert not ef.verify(shrunk).success and ef.verify(backward).success


def test_backward_funnel_raises_at_its_first_step_when_no_level_checks_out():
    # Too few samples (17 < the 25 of the Hilbert function) and no re-solve: the last step,
    # the first one backward, passes its check at no level.
    problem = ef.scenarios.dubins(n_knots=6)
    with pytest.raises(ef.CertificateError, match=r"^step 4 -> 5: no level certified to reach rho_next = 0\.05 "
                                                  r"\(certificate not verified \(status optimal, fresh-sample "
                                                  r"residual .* > tol 1e-06, 17 samples\)\)") as failure:
        ef.sampling_sos(problem, direction="backward", goal=0.05, stage="paper", n_samples=17, max_rounds=0)
    assert failure.value.knot == 4 and failure.value.funnel is None  # no step certified


def test_backward_funnel_flags_a_step_that_never_checks_out():
    problem = ef.scenarios.dubins(n_knots=6)
    flagged = ef.sampling_sos(problem, direction="backward", goal=0.05, stage="paper", n_samples=17, max_rounds=0,
                              on_failure="flag")
    assert not flagged.success and not flagged.certified
    assert not flagged.diagnostics["checked"].iloc[4]  # step 4 -> 5 on row 4, as in every funnel
    assert "first 4 -> 5" in flagged.message
