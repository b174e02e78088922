"""Funnel solvers against closed forms, against each other, the result contract, and bad input."""

import dataclasses
import math

import numpy as np
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel import CertificateError, Ellipsoid, FunnelProblem, Trajectory, linear_ellipsoid, monte_carlo, sampling_sos
from edlfunnel.funnel import DIAGNOSTIC_COLUMNS, TIMING_KEYS, linear_stage_levels
from edlfunnel.sampled import SphereProduct, sphere_hilbert_function
from edlfunnel.scenarios import dubins


def random_spd(rng, n, scale=1.0):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + n * np.eye(n))


def random_linear_problem(rng, n=3, N=12, dt=0.02):
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, 1))
    reference = Trajectory(dt * np.arange(N), np.zeros((N, n)), np.zeros((N, 1)))
    P = np.stack([random_spd(rng, n) for _ in range(N)])
    K = rng.standard_normal((N, 1, n))
    return FunnelProblem(ef.System.linear(A, B), reference, P, K, Ellipsoid(random_spd(rng, n)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("stage, order", [("paper", 1), ("paper", 3), ("discrete", 1), ("discrete", 2)])
def test_sampling_sos_matches_the_linear_closed_form(seed, stage, order):
    problem = random_linear_problem(np.random.default_rng(seed), n=3 + seed)
    funnel = sampling_sos(problem, stage=stage, order=order, seed=seed)
    exact = linear_stage_levels(problem, stage)
    assert funnel.success
    assert funnel.certified == (stage == "discrete")  # the paper's stage is a first-order condition
    np.testing.assert_allclose(funnel.rho, exact, rtol=1e-4)
    assert np.all(funnel.rho >= exact * (1 - 1e-9))  # rounded up, never below the exact level


def test_hermite_and_monomial_bases_give_the_same_funnel():
    # The same span, so the same certificate of the same model; compared without the
    # remainder, whose bound depends on where the Taylor models were evaluated.
    problem = dubins(n_knots=21)
    hermite = sampling_sos(problem, basis="hermite", remainder=False)
    monomial = sampling_sos(problem, basis="monomial", remainder=False)
    # Equal up to each step's rounding by its own rigorous residual bound, relative to the
    # step's ratio, and the solver's tolerance (1e-7 relative) per step.
    h, m = hermite.diagnostics, monomial.diagnostics
    per_step = np.nan_to_num((h["residual_bound"] + m["residual_bound"]) / h["beta"]) + 2e-7
    rounding = np.cumsum(np.where(np.arange(len(h)) == 0, 0.0, per_step))
    assert np.all(np.abs(hermite.rho - monomial.rho) <= hermite.rho * rounding)
    np.testing.assert_allclose(hermite.rho, monomial.rho, rtol=1e-3)


def test_multiplier_d_does_not_change_the_whitened_funnel():
    # (zᵀz)^d ≡ 1 on the sphere: the same optimum, so levels that differ only by the two
    # runs' rigorous roundings (d = 1's redundant basis makes its residual bound larger)
    # and the solver's tolerance per step.
    problem = dubins(n_knots=11)
    raised, plain = sampling_sos(problem, stage="paper", d=1), sampling_sos(problem, stage="paper", d=0)
    a, b = raised.to_frame().iloc[:-1], plain.to_frame().iloc[:-1]
    rounding = np.concatenate([[0.0], np.cumsum((a["residual_bound"] + b["residual_bound"]) / b["beta"] + 2e-7)])
    assert np.all(np.abs(raised.rho - plain.rho) <= plain.rho * rounding)


def test_dubins_monte_carlo_stays_inside_the_certified_funnel():
    problem = dubins()
    funnel = sampling_sos(problem)
    assert funnel.certified
    for controller, substeps in (("tracking", 1), ("tracking", 50), ("zoh", 1)):
        mc = monte_carlo(problem, n_trajectories=4000, seed=1, controller=controller, substeps=substeps)
        worst = np.max(mc.rho / funnel.rho)
        # substeps = 50 is nearly the continuous flow, which the certificate (one RK4 step
        # per interval) does not cover; it stays inside here by a wide margin but one knot.
        assert worst <= 1.0 + 1e-12, f"{controller}/{substeps}: worst ratio {worst:.6f}"
    # And the check is not vacuous: the envelope touches the funnel at the start.
    assert mc.rho[0] > 0.99 * funnel.rho[0]


def test_linear_ellipsoid_is_exact_for_a_linear_closed_loop(rng):
    problem = random_linear_problem(rng, n=3, N=8, dt=0.05)
    linear = linear_ellipsoid(problem)
    mc = monte_carlo(problem, n_trajectories=20_000, seed=3, substeps=20)
    # Monte Carlo approaches the exact image from inside; fine RK4 is close to expm.
    assert np.all(mc.rho <= linear.rho * (1 + 1e-6))
    np.testing.assert_allclose(mc.rho, linear.rho, rtol=0.05)
    assert linear.guarantee == "none" and not linear.certified


def test_hilbert_function_matches_the_sphere_closed_form():
    for n in (2, 3, 6):
        for m in (2, 3, 4):
            assert SphereProduct((n,)).hilbert_function(m) == sphere_hilbert_function(n, m)
    assert SphereProduct((6, 3)).hilbert_function(4) == 606  # S^5 x S^2, DESIGN.md


def test_too_few_samples_are_caught_by_the_fresh_sample_check():
    problem = dubins(n_knots=6)
    hilbert = 25  # S^2 at degree 4 (the paper stage at order 3)
    with pytest.raises(CertificateError, match="not verified") as info:
        sampling_sos(problem, stage="paper", n_samples=hilbert - 8, max_rounds=0)
    assert info.value.knot == 0
    flagged = sampling_sos(problem, stage="paper", n_samples=hilbert - 8, max_rounds=0, on_failure="flag")
    assert not flagged.success and not flagged.certified and "failed their check" in flagged.message
    assert not flagged.diagnostics["checked"].iloc[:-1].any()
    # Re-solving with twice the samples repairs the first step, and the larger set is kept.
    repaired = sampling_sos(problem, stage="paper", n_samples=hilbert - 8, max_rounds=1)
    assert repaired.success
    assert repaired.diagnostics["rounds"].tolist()[:-1] == [1, 0, 0, 0, 0]
    assert (repaired.diagnostics["samples"].iloc[:-1] == 2 * (hilbert - 8)).all()


def test_results_are_deterministic_and_the_seed_record_repeats_them():
    problem = dubins(n_knots=11)
    np.testing.assert_array_equal(sampling_sos(problem, seed=4).rho, sampling_sos(problem, seed=4).rho)
    np.testing.assert_array_equal(monte_carlo(problem, n_trajectories=100, seed=4).rho,
                                  monte_carlo(problem, n_trajectories=100, seed=4).rho)
    generator = np.random.default_rng(11)
    generator.random(7)  # a generator in some state
    first = monte_carlo(problem, n_trajectories=100, seed=generator)
    assert isinstance(first.seed, dict)
    again = monte_carlo(problem, n_trajectories=100, seed=first.seed)
    np.testing.assert_array_equal(first.rho, again.rho)
    fresh = sampling_sos(problem, seed=None)
    np.testing.assert_array_equal(fresh.rho, sampling_sos(problem, seed=fresh.seed).rho)


@pytest.mark.parametrize("method, options, guarantee, certified, says", [
    ("sampling_sos", {}, "exact step", True, "10 steps certified for the exact RK4 step"),
    ("sampling_sos", dict(remainder=False), "Taylor model", False, "10 steps certified for the order-3 Taylor model only"),
    ("sampling_sos", dict(stage="paper"), "first-order condition", False,
     "10 steps certified for the paper's first-order condition only"),
    # Below λ_max(P_1, M_1) the steps still bound the exact step, but S_1 sticks out of F_1.
    ("sampling_sos", dict(initial_level=0.05), "exact step", False, "the initial set is not inside the first slice"),
    ("sampling_sos", dict(shapes="optimized"), "exact step", True, "10 shape-optimised steps certified for the exact"),
    ("sampling_sos", dict(shapes="optimized", remainder=False), "Taylor model", False,
     "certified for the order-4 Taylor model only"),
    ("sampling_sos", dict(order=2), "exact step", True, "10 steps certified for the exact RK4 step"),
    ("multiplier_sos", {}, "first-order condition", False, "10 steps certified for the paper's first-order condition"),
    ("monte_carlo", dict(n_trajectories=50), "none", False, "envelope of 50 simulated trajectories"),
    ("linear_ellipsoid", {}, "none", False, "through the closed-loop linearisation"),
])
def test_each_method_and_option_makes_its_own_claim(method, options, guarantee, certified, says):
    # The guarantee is the one of its method and options (result.GUARANTEES), not any of them.
    problem = dubins(n_knots=11)
    funnel = ef.compute_funnel(problem, method, **options)
    assert (funnel.method, funnel.guarantee, funnel.certified, funnel.success) == (method, guarantee, certified, True)
    assert says in funnel.message, funnel.message
    assert funnel.timing["total"] > 0 and funnel.problem is problem
    sos = method in ("sampling_sos", "multiplier_sos")
    assert len(funnel.certificates) == (problem.n_knots - 1 if sos else 0)
    if certified:
        # The initial set lies in the first slice: M_1 − P_0 / ρ_0 ⪰ 0 (up to round-off).
        M = problem.initial_set.matrix
        assert np.linalg.eigvalsh(M - funnel.P[0] / funnel.rho[0])[0] >= -1e-12 * np.linalg.norm(M, 2)
    elif guarantee == "exact step":
        assert problem.initial_rho() > funnel.rho[0]


@pytest.mark.parametrize("method, options", [
    ("sampling_sos", {}), ("sampling_sos", dict(stage="paper")), ("sampling_sos", dict(shapes="optimized")),
    ("sampling_sos", dict(direction="backward", goal=0.0144)), ("multiplier_sos", {}),
    ("monte_carlo", dict(n_trajectories=50, seed=1)), ("linear_ellipsoid", {}),
])
def test_every_method_fills_exactly_the_timing_schema(method, options):
    funnel = ef.compute_funnel(dubins(n_knots=11), method, **options)
    assert list(funnel.timing) == list(TIMING_KEYS) == ["total", "solver", "stages"]
    assert all(isinstance(value, float) and math.isfinite(value) and value >= 0 for value in funnel.timing.values())
    assert funnel.timing["stages"] == funnel.timing["total"] - funnel.timing["solver"]
    solves = method in ("sampling_sos", "multiplier_sos")
    assert (funnel.timing["solver"] > 0) if solves else (funnel.timing["solver"] == 0.0)  # 0.0: no SDP


def test_a_funnel_refuses_a_timing_outside_the_schema():
    funnel = linear_ellipsoid(dubins(n_knots=4))
    with pytest.raises(ValueError, match=r"missing \['solver', 'stages'\]"):
        dataclasses.replace(funnel, timing={"total": 1.0})
    with pytest.raises(ValueError, match=r"extra \['simulation'\]"):
        dataclasses.replace(funnel, timing=dict(funnel.timing, simulation=1.0))
    with pytest.raises(TypeError, match="number of seconds"):
        dataclasses.replace(funnel, timing=dict(funnel.timing, total="fast"))
    # Built by hand, without timing: every key, NaN (not measured).
    built = ef.Funnel(t=funnel.t, rho=funnel.rho, P=funnel.P, reference=funnel.reference, method="linear_ellipsoid")
    assert list(built.timing) == list(TIMING_KEYS) and all(math.isnan(value) for value in built.timing.values())


def _log_volume_from_axes(funnel):
    """log vol(F_k) / vol(unit ball) as the sum of the log semi-axes √(2ρ_k / λ_i(P_k))."""
    return np.array([np.sum(np.log(np.sqrt(2 * rho / np.linalg.eigvalsh(P)))) for rho, P in zip(funnel.rho, funnel.P)])


@pytest.mark.parametrize("method, options", [
    ("sampling_sos", {}), ("sampling_sos", dict(stage="paper")), ("sampling_sos", dict(shapes="optimized")),
    ("multiplier_sos", {}), ("monte_carlo", dict(n_trajectories=200, seed=1)), ("linear_ellipsoid", {}),
])
def test_diagnostics_agree_with_quantities_recomputed_from_the_funnel(method, options):
    problem = dubins(n_knots=11)
    funnel = ef.compute_funnel(problem, method, **options)
    frame = funnel.to_frame()
    assert list(frame.columns) == list(DIAGNOSTIC_COLUMNS)[:3] + ["log_volume"] + list(DIAGNOSTIC_COLUMNS)[3:]
    np.testing.assert_array_equal(frame["knot"], np.arange(11))
    np.testing.assert_array_equal(frame["rho"], funnel.rho)
    np.testing.assert_allclose(frame["log_volume"], _log_volume_from_axes(funnel), rtol=1e-12, atol=1e-12)
    steps = frame.iloc[:-1]  # row k: the step k -> k+1
    ratio = funnel.rho[1:] / funnel.rho[:-1]
    if method == "sampling_sos" and options.get("shapes") == "optimized":
        # Level-1 shapes S_k with ρ_k = det(S_k)^(-1/n) and P_k = ρ_k S_k: det P_k = 1.
        np.testing.assert_allclose(np.linalg.det(funnel.P), 1.0, rtol=1e-10)
        assert (steps["beta"] == 1.0).all()
        model = 1.0 + steps["residual_bound"]
        # (remainder_share is 1 − model / level: its subtraction costs digits.)
        np.testing.assert_allclose(steps["remainder_share"], steps["remainder"] / (model + steps["remainder"]),
                                   rtol=1e-9)
    elif method in ("sampling_sos", "multiplier_sos"):
        # ρ_{k+1} = (β_k + its rounding) ρ_k, plus the remainder's share on the exact step.
        remainder = steps["remainder"].fillna(0.0).to_numpy()
        rounded = steps["beta"] + steps["residual_bound"]
        np.testing.assert_allclose(funnel.rho[1:], rounded * funnel.rho[:-1] + remainder, rtol=1e-12)
        if options.get("stage") != "paper" and method == "sampling_sos":
            assert (remainder > 0).all()
            np.testing.assert_allclose(steps["remainder_share"], remainder / funnel.rho[1:], rtol=1e-9)
        else:
            np.testing.assert_allclose(ratio, rounded, rtol=1e-12)
    if method in ("sampling_sos", "multiplier_sos"):
        assert steps["checked"].all() and (steps["residual_max"] <= 1e-6).all()
        assert (steps["residual_bound"] >= 0).all() and (steps["rows"] <= steps["samples"].fillna(np.inf)).all()
    if method == "sampling_sos":
        eigenvalues = np.linalg.eigvalsh(problem.P if options.get("shapes") != "optimized" else funnel.P)
        np.testing.assert_allclose(frame["condition"], eigenvalues[:, -1] / eigenvalues[:, 0], rtol=1e-8)
    if method == "monte_carlo":
        values = np.array([funnel.value(k, funnel.trajectories[k]) for k in range(11)])
        np.testing.assert_allclose(frame["rho"], values.max(axis=1), rtol=1e-14)
        np.testing.assert_array_equal(frame["argmax_trajectory"], values.argmax(axis=1))
        assert (frame["trajectories"] == 200).all() and frame["samples"].isna().all()


def _assert_read_only(array, name):
    with pytest.raises(ValueError, match="read-only"):
        array.flat[0] = -5  # .flat: the same write for every shape and dtype
    assert not array.flags.writeable, name


def test_a_funnel_cannot_be_changed_after_the_fact():
    problem = dubins(n_knots=21)
    funnel = sampling_sos(problem)
    # Every array field, the reference it is centred on and the problem it solved.
    arrays = {"rho": funnel.rho, "t": funnel.t, "P": funnel.P, "reference.t": funnel.reference.t,
              "reference.x": funnel.reference.x, "reference.u": funnel.reference.u,
              "problem.P": funnel.problem.P, "problem.K": funnel.problem.K}
    # And every array of every stored certificate.
    assert len(funnel.certificates) == 20
    for k, certificate in enumerate(funnel.certificates):
        arrays[f"certificates[{k}].residual_monomials"] = certificate.residual_monomials
        arrays[f"certificates[{k}].basis.exponents"] = certificate.basis.exponents
        for b, gram in enumerate(certificate.gram):
            arrays[f"certificates[{k}].gram[{b}]"] = gram
        for b, (rows, reduction) in enumerate(certificate.basis.blocks):
            arrays[f"certificates[{k}].basis.blocks[{b}]"] = rows
            arrays[f"certificates[{k}].basis.blocks[{b}] reduction"] = reduction
    for name, array in arrays.items():
        _assert_read_only(array, name)
    # The records and timings are read-only mappings; the diagnostics a fresh copy.
    with pytest.raises(TypeError):
        funnel.records[1]["beta"] = 99.0
    with pytest.raises(TypeError):
        funnel.timing["total"] = 0.0
    frame = funnel.diagnostics
    frame.loc[1, "beta"] = 99.0
    assert funnel.diagnostics.loc[1, "beta"] != 99.0
    # No attribute can be rebound, on the funnel or on a certificate.
    with pytest.raises(dataclasses.FrozenInstanceError):
        funnel.rho = np.ones(21)
    with pytest.raises(dataclasses.FrozenInstanceError):
        funnel.certificates[0].beta = 0.0
    with pytest.raises(ValueError, match="certified only"):
        dataclasses.replace(funnel, success=False)


def test_funnel_and_certificate_arrays_are_frozen_copies_of_what_they_were_given():
    problem = dubins(n_knots=21)
    funnel = sampling_sos(problem)
    # A caller's arrays stay the caller's: writable, and writing them changes nothing stored.
    rho, P = np.array(funnel.rho), np.array(funnel.P)
    copy = dataclasses.replace(funnel, rho=rho, P=P)
    rho[3], P[3, 0, 0] = -1.0, -1.0
    assert copy.rho[3] == funnel.rho[3] and copy.P[3, 0, 0] == funnel.P[3, 0, 0]
    shape = np.eye(3)
    certificate = dataclasses.replace(funnel.certificates[0], shape=shape)
    _assert_read_only(certificate.shape, "shape")
    shape[0, 0] = 7.0
    assert certificate.shape[0, 0] == 1.0
    # Monte Carlo funnels keep their trajectories read-only too.
    mc = monte_carlo(problem, n_trajectories=20, seed=0)
    assert mc.trajectories is not None
    _assert_read_only(mc.trajectories, "trajectories")


def test_a_funnel_reference_built_from_a_view_cannot_be_changed_through_its_base():
    problem = dubins(n_knots=21)
    base = np.array(problem.reference.x)
    reference = Trajectory(problem.reference.t, base[:, :], problem.reference.u)
    funnel = linear_ellipsoid(dataclasses.replace(problem, reference=reference))
    before = float(funnel.reference.x[0, 0])
    base[0, 0] += 1.0
    assert funnel.reference.x[0, 0] == before
    # The caller's gain array stays theirs: writable, and decoupled from the problem.
    gains = np.array(problem.K)
    copy = dataclasses.replace(problem, K=gains)
    gains[0] += 1.0
    np.testing.assert_array_equal(copy.K, problem.K)


def test_funnel_result_api():
    problem = dubins(n_knots=11)
    funnel = sampling_sos(problem)
    frame = funnel.to_frame()
    assert list(frame["knot"]) == list(range(11)) and {"rho", "log_volume", "residual_max", "status"} <= set(frame)
    k = 5
    inside = funnel.slice(k).sample_interior(50, 0)
    assert funnel.contains(k, inside).all()
    assert not funnel.contains(k, funnel.reference.x[k] + 10 * (inside - funnel.reference.x[k])).any()
    with pytest.raises(IndexError):
        funnel.contains(11, inside)


def test_funnel_problem_rejects_bad_input():
    good = dubins(n_knots=6)
    P_bad = np.array(good.P)
    P_bad[3] = -P_bad[3]
    with pytest.raises(ValueError, match=r"P\[3\] must be positive definite"):
        FunnelProblem(good.system, good.reference, P_bad, good.K, good.initial_set)
    with pytest.raises(ValueError, match="K must have shape"):
        FunnelProblem(good.system, good.reference, good.P, good.K[:, :, :2], good.initial_set)
    with pytest.raises(ValueError, match="initial_set must have dimension 3"):
        FunnelProblem(good.system, good.reference, good.P, good.K, Ellipsoid(np.eye(2)))
    with pytest.raises(ValueError, match="centred"):
        FunnelProblem(good.system, good.reference, good.P, good.K, Ellipsoid(np.eye(3), np.ones(3)))
    P_nan = np.array(good.P)
    P_nan[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="P contains NaN"):
        FunnelProblem(good.system, good.reference, P_nan, good.K, good.initial_set)
    with pytest.raises(ValueError, match="basis"):
        sampling_sos(good, basis="legendre")
    with pytest.raises(ValueError, match="non-empty"):
        Ellipsoid(np.zeros((0, 0)))


@pytest.mark.parametrize("name, value, error, message", [
    ("initial_set", "not a set", TypeError, "initial_set must be an Ellipsoid"),
    ("initial_set", Ellipsoid(np.eye(2)), ValueError, "initial_set must have dimension 3, got 2"),
    ("initial_set", Ellipsoid(np.eye(3), np.ones(3)), ValueError, r"initial_set must be centred at 0 \(it is a set"),
    ("disturbance_set", None, ValueError, "the system has 2 disturbances: disturbance_set is required"),
    ("disturbance_set", "not a set", TypeError, "disturbance_set must be an Ellipsoid"),
    ("disturbance_set", Ellipsoid(np.eye(3)), ValueError, "disturbance_set must have dimension 2, got 3"),
    ("disturbance_set", Ellipsoid(np.eye(2), np.ones(2)), ValueError,
     r"disturbance_set must be centred at 0 \(w = 0 is nominal\)"),
])
def test_funnel_problem_names_a_bad_set(name, value, error, message):
    good = dubins(n_knots=6, wind=0.1)
    with pytest.raises(error, match=message):
        dataclasses.replace(good, **{name: value})


def test_a_non_positive_level_raises_with_the_knot():
    # x' = u, u = -50 x: over a 0.1 s step the first-order bound is rho_k (1 - 2 * 50 * 0.1) < 0.
    system = ef.System.linear(np.zeros((1, 1)), np.ones((1, 1)))
    t = np.array([0.0, 0.001, 0.101, 0.102])
    reference = Trajectory(t, np.zeros((4, 1)), np.zeros((4, 1)))
    problem = FunnelProblem(system, reference, np.ones((4, 1, 1)), 50 * np.ones((4, 1, 1)), Ellipsoid(np.eye(1)))
    with pytest.raises(CertificateError, match="non-positive level") as info:
        sampling_sos(problem, stage="paper")
    assert info.value.knot == 1


@pytest.mark.parametrize("options, message", [
    # solver="NOPE" used to be accepted and to fail seconds later as an SDP failure.
    (dict(solver="NOPE"), r"solver must be 'ipm' \(the structured interior-point method\), 'CLARABEL' or 'SCS'.*"
                          r"got 'NOPE'"),
    (dict(solver="clarabel"), r"cvxpy names are upper case: 'CLARABEL'"),
    (dict(solver="MOSEK"), r"solver='MOSEK' is not installed"),
    (dict(solver=3), r"solver must be"),
    # d had no upper bound: d = 5 ran for minutes in a QR before refusing.
    (dict(d=5), r"d must be an integer in 0 … 2, got 5: .*only raises the Gram basis degree"),
    (dict(d=-1), r"d must be an integer in 0 … 2, got -1"),
    (dict(d=1.5), r"d must be an integer in 0 … 2"),
    (dict(shapes="optimized", solver="SCS"), r"shapes='optimized' is solved by the structured method"),
])
def test_bad_options_are_refused_when_the_options_are_built(options, message):
    with pytest.raises(ValueError, match=message):
        ef.funnel.SamplingSOSOptions(**options)
    with pytest.raises(ValueError, match=message):
        sampling_sos(dubins(n_knots=3), **options)


def test_a_multiplier_solver_must_solve_sdps():
    with pytest.raises(ValueError, match=r"solver must be 'CLARABEL' or 'SCS'.*got 'ipm'"):
        ef.funnel.MultiplierSOSOptions(solver="ipm")
    with pytest.raises(ValueError, match="got 'NOPE'"):
        ef.multiplier_sos(dubins(n_knots=3), solver="NOPE")


def test_a_program_too_large_to_build_is_refused_before_anything_is_sampled():
    entry = ef.scenarios.msl_entry_funnel()
    with pytest.raises(ValueError, match=r"order=2 and d=2 make an identity of degree 8 in 10 coordinates "
                                         r"\(43758 monomials > 10000; n = 6, p = 2\)"):
        ef.funnel.SamplingSOSOptions(d=2).resolved(entry)


def test_a_remainder_failure_names_the_order_and_what_to_try():
    # It used to say "the order-r model" literally, with no next step.
    with pytest.raises(CertificateError, match=r"step 32 -> 33: the remainder bound adds .* the order-2 Taylor model "
                                               r"describes the step; try a smaller initial set or disturbance set W, "
                                               r"shorter steps \(more knots\), shape-optimised slices .* or a higher "
                                               r"order \(order=3"):
        sampling_sos(dubins(wind=0.05))


def test_a_step_above_max_level_is_flagged_at_its_step_and_the_others_keep_their_levels():
    # max_level refuses a step whose certified level exceeds it, whatever its certificate:
    # set between the highest level of the free run and the next highest, it refuses
    # exactly the step to the highest level.
    problem = dubins(n_knots=11, wind=0.02)
    free = sampling_sos(problem)
    assert free.certified
    k = int(np.argmax(free.rho[1:]))  # step k -> k + 1 reaches the highest level
    max_level = 0.5 * (free.rho[k + 1] + np.max(np.delete(free.rho[1:], k)))
    assert 0 < k < problem.n_knots - 2  # a step with steps before and after it
    flagged = sampling_sos(problem, max_level=max_level, on_failure="flag")
    assert not flagged.success and not flagged.certified and flagged.guarantee == "exact step"
    checked = flagged.diagnostics["checked"].to_numpy(dtype=bool)
    assert np.flatnonzero(~checked).tolist() == [k]  # step k on row k
    assert (f"1 step(s) failed their check (first {k} -> {k + 1}: level {free.rho[k + 1]:.3g} exceeds max_level "
            f"{max_level:g}); their levels are best effort") in flagged.message
    assert not flagged.certificates[k].checked and all(c.checked for i, c in enumerate(flagged.certificates) if i != k)
    # Its level is the certified one (only max_level refused it), so every level is the free run's.
    np.testing.assert_array_equal(flagged.rho, free.rho)
    # The default raises at the same step and hands back the steps before it, certified:
    # those of a run that stops there.
    with pytest.raises(CertificateError, match=rf"^step {k} -> {k + 1}: level .* exceeds max_level") as failure:
        sampling_sos(problem, max_level=max_level)
    assert failure.value.knot == k
    done = failure.value.funnel
    assert done.certified and done.n_knots == k + 1
    np.testing.assert_array_equal(done.rho, free.rho[: k + 1])
    np.testing.assert_array_equal(done.rho, sampling_sos(problem.segment(0, k + 1)).rho)


def test_a_time_limit_stops_before_the_next_step_whatever_on_failure():
    # time_limit is documented to raise, naming the step about to start, even with "flag".
    problem = dubins(n_knots=6)
    for on_failure in ("raise", "flag"):
        with pytest.raises(CertificateError, match=r"^step 0 -> 1: the time limit of 1e-09 s was reached") as failure:
            sampling_sos(problem, time_limit=1e-9, on_failure=on_failure)
        assert failure.value.knot == 0 and failure.value.funnel is None
