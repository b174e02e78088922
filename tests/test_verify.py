"""verify and Funnel cannot be fooled: every variant of a certified funnel whose data changed fails, naming the knot and what.

The tamper cases of issue 18 are reproduced one by one (each passed ``verify`` before, with
``certified`` still True), then further ones: each must be refused by ``Funnel`` while it
claims anything, and fail ``verify`` once it claims nothing, with a message naming the
knot and what changed. The untouched funnels pass, and the slices mean what the funnel
says they mean (checked against the exact closed-loop step).
"""

import dataclasses
import importlib
import re

import numpy as np
import pytest

import edlfunnel as ef
from edlfunnel.trajectory import Trajectory, closed_loop_step

R = dataclasses.replace
CLAIMS_NOTHING = dict(certified=False, guarantee="none")


@pytest.fixture(scope="module")
def dubins11():
    return ef.scenarios.dubins(n_knots=11)


@pytest.fixture(scope="module")
def funnels(dubins11):
    return {
        "fixed": ef.sampling_sos(dubins11),
        "optimized": ef.sampling_sos(dubins11, shapes="optimized", wrap_steps=4),
        "multiplier": ef.multiplier_sos(dubins11),
        "backward": ef.sampling_sos(dubins11, direction="backward", goal=0.02),
    }


def _scaled(n, knot, factor):
    scale = np.ones(n)
    scale[knot] = factor
    return scale[:, None, None]


def _shifted(reference, dx):
    return Trajectory(reference.t, reference.x + np.array([dx, 0.0, 0.0]), reference.u)


def _lower_after(rho, knot, factor):
    return np.r_[rho[: knot + 1], rho[knot + 1 :] * factor]


def _swap(certificates, a, b):
    swapped = list(certificates)
    swapped[a], swapped[b] = R(certificates[b], knot=a), R(certificates[a], knot=b)
    return tuple(swapped)


def _replace_certificate(certificates, k, **changes):
    changed = list(certificates)
    changed[k] = R(certificates[k], **changes)
    return tuple(changed)


#: (name, funnel, changes(funnel, problem) -> dict, what the message must name). The first
#: nine are the issue's reproductions.
TAMPERINGS = [
    ("P[5] x 100", "fixed", lambda f, p: dict(P=f.P * _scaled(f.n_knots, 5, 100.0)), r"knot 5: P\[5\]"),
    ("reference shifted by 0.3 m", "fixed", lambda f, p: dict(reference=_shifted(f.reference, 0.3)),
     r"knot 0: the funnel's reference is not the problem's"),
    ("2 of 10 certificates, later levels / 1000", "fixed",
     lambda f, p: dict(certificates=f.certificates[:2], rho=_lower_after(f.rho, 2, 1e-3)),
     r"no certificate for step\(s\) 2, 3"),
    ("step 0's certificate 10 times", "fixed", lambda f, p: dict(certificates=(f.certificates[0],) * 10),
     r"repeated certificate\(s\) for step\(s\) 0"),
    ("last certificate dropped", "fixed", lambda f, p: dict(certificates=f.certificates[:-1]),
     r"no certificate for step\(s\) 9"),
    ("rho_0 halved", "fixed", lambda f, p: dict(rho=np.r_[f.rho[0] / 2, f.rho[1:]]),
     r"knot 0: the initial set S_1 is not inside slice 0"),
    ("problem with a 10x initial set", "fixed",
     lambda f, p: dict(problem=R(p, initial_set=ef.Ellipsoid(p.initial_set.matrix / 100))),
     r"step 0 -> 1: the problem's initial set is not the one certified"),
    ("optimised: P[0] x 4", "optimized", lambda f, p: dict(P=f.P * _scaled(f.n_knots, 0, 4.0)),
     r"knot 0: the initial set S_1 is not inside slice 0"),
    ("optimised: 3 certificates, later levels / 1000", "optimized",
     lambda f, p: dict(certificates=f.certificates[:3], rho=_lower_after(f.rho, 3, 1e-3)),
     r"no certificate for step\(s\) 3, 4"),
    # Further tamperings.
    ("a Gram block perturbed", "fixed",
     lambda f, p: dict(certificates=_replace_certificate(
         f.certificates, 4, gram=tuple(g + 0.05 * np.eye(g.shape[0]) for g in f.certificates[4].gram))),
     r"step 4 -> 5: the certificate supports rho\[5\]"),
    # A lower β with the same Gram matrices proves the same level (the residual bound takes
    # the difference): only the certificate's fingerprint says it changed.
    ("a certificate's beta lowered", "fixed",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 3, beta=0.9 * f.certificates[3].beta)),
     r"step 3 -> 4: the certificate itself changed after the solve"),
    ("a certificate's beta and the level after it lowered", "fixed",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 3, beta=0.9 * f.certificates[3].beta,
                                                         level_to=0.9 * f.rho[4]),
                       rho=np.r_[f.rho[:4], 0.9 * f.rho[4], f.rho[5:]]),
     r"step 3 -> 4: the certificate supports rho\[4\]"),
    ("two certificates swapped, knots relabelled", "fixed",
     lambda f, p: dict(certificates=_swap(f.certificates, 3, 4)), r"step 3 -> 4: the certificate was computed for rho"),
    ("every level x 0.9 after the first", "fixed", lambda f, p: dict(rho=_lower_after(f.rho, 0, 0.9)),
     r"step 0 -> 1: the certificate was computed for rho\[1\]"),
    ("every level x 2 (a looser, unproved funnel)", "fixed", lambda f, p: dict(rho=2 * f.rho),
     r"step 0 -> 1: the certificate was computed for rho\[0\]"),
    ("options claim another order", "fixed", lambda f, p: dict(options=R(f.options, order=2)),
     r"step 0 -> 1: the options differ from those certified \(order 3 -> 2\)"),
    ("problem with other gains at knot 6", "fixed",
     lambda f, p: dict(problem=R(p, K=p.K * _scaled(p.n_knots, 6, 1.5))),
     r"step 6 -> 7: the problem's gains over the step are not those certified"),
    ("problem with other dynamics", "fixed",
     lambda f, p: dict(problem=R(p, system=ef.scenarios.dubins(n_knots=11, speed=1.1).system)),
     r"step 0 -> 1: the problem's dynamics are not those certified"),
    ("problem with other shapes", "fixed",
     lambda f, p: dict(problem=R(p, P=p.P * _scaled(p.n_knots, 7, 2.0)), P=p.P * _scaled(p.n_knots, 7, 2.0)),
     r"step 6 -> 7: the problem's shapes"),
    ("knot times shifted", "fixed", lambda f, p: dict(t=f.t + 1.0), r"knot 0: the funnel's knot times are not the "
                                                                     r"problem's \(t\[0\] = 1 against 0\)"),
    ("a segment's problem", "fixed", lambda f, p: dict(problem=p.segment(0, 6)), r"the funnel has 11 knots, the "
                                                                                  r"problem 6"),
    ("a certificate relabelled between boundary and ball", "fixed",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 2, interior=not f.certificates[2].interior)),
     r"step 2 -> 3: the certificate's variety"),
    ("residual monomials truncated", "fixed",
     lambda f, p: dict(certificates=_replace_certificate(
         f.certificates, 5, residual_monomials=f.certificates[5].residual_monomials[:-3])),
     r"step 5 -> 6: its \d+ residual monomials are not a basis"),
    ("optimised: a certificate claims a smaller image", "optimized",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 6, shape=1.5 * f.certificates[6].shape)),
     r"step 6 -> 7: slice 7 of the funnel does not contain the certified image of slice 4"),
    ("optimised: a slice inside its window shrunk", "optimized",
     lambda f, p: dict(P=f.P * _scaled(f.n_knots, 6, 1.2)),
     r"step 5 -> 6: the funnel's slice 6 \(P\[6\], rho\[6\]\) is not the one"),
    ("optimised: the options claim restartable slices", "optimized",
     lambda f, p: dict(options=R(f.options, wrap_steps=1)), r"options differ from those certified \(wrap_steps 4 -> 1\)"),
    ("optimised: a certificate's window moved", "optimized",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 5, anchor=5)),
     r"step 5 -> 6: the certificate bounds the image of slice 5"),
    ("multiplier: a level lowered", "multiplier", lambda f, p: dict(rho=_lower_after(f.rho, 5, 0.9)),
     r"step 5 -> 6: the certificate was computed for rho\[6\]"),
    ("multiplier: the Gram matrix halved", "multiplier",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 3, gram=0.5 * f.certificates[3].gram)),
     r"step 3 -> 4: the certificate supports rho\[4\]"),
    ("multiplier: the free multiplier zeroed", "multiplier",
     lambda f, p: dict(certificates=_replace_certificate(f.certificates, 2,
                                                         multiplier=0.0 * f.certificates[2].multiplier)),
     r"step 2 -> 3: the certificate supports rho\[3\]"),
    ("backward: another goal", "backward", lambda f, p: dict(options=R(f.options, goal=0.01)),
     r"knot 10: the last slice is not inside the goal"),
]


@pytest.mark.parametrize("name, which, changes, named", TAMPERINGS, ids=[t[0] for t in TAMPERINGS])
def test_a_tampered_funnel_is_refused_while_it_claims_and_fails_verify_once_it_does_not(funnels, dubins11, name,
                                                                                      which, changes, named):
    funnel = funnels[which]
    assert ef.verify(funnel).success
    variant = changes(funnel, dubins11)
    # While it keeps its claim, the Funnel refuses it (the message names the same thing).
    with pytest.raises(ValueError, match="not backed by this funnel's certificates"):
        R(funnel, **variant)
    # Claiming nothing, it constructs, and verify fails it with the knot and what changed.
    report = ef.verify(R(funnel, **variant, **CLAIMS_NOTHING))
    assert not report.success
    assert any(re.search(named, failure) for failure in report.failures), report.failures
    assert report.message.startswith("not verified: ")


def test_the_untouched_funnels_and_their_identical_copies_pass(funnels):
    for funnel in funnels.values():
        report = ef.verify(funnel, seed=7)
        assert report.success and not report.failures and len(report.frame) == funnel.n_knots - 1
        assert list(report.frame.columns) == list(ef.funnel.VERIFY_COLUMNS)
        assert report.frame["margin"].max() <= 1e-9
        # A copy of the same data is the same claim.
        copy = R(funnel, rho=np.array(funnel.rho), P=np.array(funnel.P))
        assert copy.certified == funnel.certified and ef.verify(copy).success


def test_verify_rederives_the_steps_from_the_funnel_and_not_from_the_fingerprints(funnels):
    # Certificates whose fingerprints are forged to match a changed funnel still fail: the
    # steps are recomputed from the funnel's own levels.
    funnel = funnels["fixed"]
    rho = np.r_[funnel.rho[:5], 0.8 * funnel.rho[5], funnel.rho[6:]]
    forged = [R(c, level_from=float(rho[c.knot]), level_to=float(rho[c.knot + 1])) for c in funnel.certificates]
    sealed = ef.funnel.claims.seal(forged, funnel.problem, funnel.P, rho, funnel.options)
    variant = R(funnel, rho=rho, certificates=sealed, **CLAIMS_NOTHING)
    report = ef.verify(variant)
    assert not report.success and report.frame["holds"].iloc[:4].all() and not report.frame["holds"].iloc[4]
    assert any(failure.startswith("step 4 -> 5: the certificate supports rho[5]") for failure in report.failures)


def test_verify_refuses_what_has_no_certificates_and_reports_what_cannot_be_checked(dubins11, funnels):
    with pytest.raises(ValueError, match="carries none"):
        ef.verify(ef.linear_ellipsoid(dubins11))
    with pytest.raises(TypeError, match="must be an edlfunnel Funnel"):
        ef.verify(funnels["fixed"].certificates)
    with pytest.raises(ValueError, match="check_factor"):
        ef.verify(funnels["fixed"], check_factor=1)
    orphan = ef.verify(R(funnels["fixed"], problem=None, **CLAIMS_NOTHING))
    assert not orphan.success and "no problem attached" in orphan.failures[0]
    relabelled = ef.verify(R(funnels["fixed"], method="multiplier_sos", **CLAIMS_NOTHING))
    assert not relabelled.success and not relabelled.frame["holds"].any()


# ----------------------------------------------------------------------------------------
# What Funnel refuses
# ----------------------------------------------------------------------------------------

def test_funnel_refuses_a_certified_claim_without_certificates_or_a_certifying_guarantee(dubins11, funnels):
    linear = ef.linear_ellipsoid(dubins11)
    with pytest.raises(ValueError, match="needs the certificates of an SOS solver"):
        R(linear, certified=True, guarantee="exact step")
    with pytest.raises(ValueError, match="needs the certificates of an SOS solver"):
        R(linear, guarantee="Taylor model")
    fixed = funnels["fixed"]
    with pytest.raises(ValueError, match="no certificate for step"):
        R(fixed, certificates=())
    with pytest.raises(ValueError, match="is not what these options certify"):
        R(fixed, guarantee="Taylor model", certified=False)
    with pytest.raises(ValueError, match="certified only with success=True and guarantee='exact step'"):
        R(funnels["multiplier"], certified=True)
    with pytest.raises(ValueError, match="needs the problem"):
        R(fixed, problem=None)
    with pytest.raises(TypeError, match="certified must be True or False"):
        R(fixed, certified="yes")


def test_funnel_refuses_success_over_certificates_that_failed_their_check(dubins11):
    flagged = ef.sampling_sos(dubins11, on_failure="flag", tol=1e-30, max_rounds=0)
    assert not flagged.success and not flagged.certified
    assert not all(c.checked for c in flagged.certificates)
    with pytest.raises(ValueError, match="failed its own check"):
        R(flagged, success=True)
    with pytest.raises(ValueError, match="failed its own check"):
        R(flagged, success=True, certified=True)


def test_the_claim_fields_are_derived_and_cannot_be_given(funnels):
    optimized = funnels["optimized"]
    with pytest.raises(ValueError, match="init=False"):
        R(optimized, slice_meaning="one-step invariant")
    with pytest.raises(TypeError, match="disturbance_model"):
        ef.Funnel(t=optimized.t, rho=optimized.rho, P=optimized.P, reference=optimized.reference,
                  method="sampling_sos", disturbance_model="per step")
    assert [f.name for f in dataclasses.fields(ef.Funnel) if f.name in ("slice_meaning", "disturbance_model")] == [
        "slice_meaning", "disturbance_model"]


# ----------------------------------------------------------------------------------------
# What the slices mean, in every result
# ----------------------------------------------------------------------------------------

def _claim(funnel):
    return funnel.slice_meaning, funnel.disturbance_model


def test_every_solver_says_what_its_slices_mean_and_which_disturbances_it_covers():
    calm, windy = ef.scenarios.dubins(n_knots=11), ef.scenarios.dubins(n_knots=21, wind=0.005)
    cases = {
        "fixed, no wind": (ef.sampling_sos(calm), ("one-step invariant", "none")),
        "fixed, wind": (ef.sampling_sos(windy), ("one-step invariant", "per step")),
        "optimised, wrap 1": (ef.sampling_sos(windy, shapes="optimized", wrap_steps=1),
                              ("one-step invariant", "per step")),
        "optimised, wrap 4": (ef.sampling_sos(windy, shapes="optimized", wrap_steps=4),
                              ("trajectories from S1", "held over windows of 4 knots")),
        "optimised, one window": (ef.sampling_sos(windy.segment(0, 6), shapes="optimized"),
                                  ("trajectories from S1", "constant over the flight")),
        "multiplier": (ef.multiplier_sos(windy), ("one-step invariant", "per step")),
        "monte carlo": (ef.monte_carlo(windy, n_trajectories=20), ("estimate", "constant over the flight")),
        "linear": (ef.linear_ellipsoid(windy), ("estimate", "per step")),
    }
    for name, (funnel, expected) in cases.items():
        assert _claim(funnel) == expected, name
        assert funnel.slice_meaning in ef.funnel.SLICE_MEANINGS
        assert f"slices={expected[0]!r}" in repr(funnel) and f"disturbance={expected[1]!r}" in repr(funnel)
    for name in ("fixed, wind", "optimised, wrap 1", "multiplier"):
        assert "one-step invariant (restartable)" in cases[name][0].message
    assert "w in W per step" in cases["fixed, wind"][0].message
    assert "trajectories from S_1 only (not restartable)" in cases["optimised, wrap 4"][0].message
    assert "w in W held over windows of 4 knots" in cases["optimised, wrap 4"][0].message
    assert "constant over the flight" in cases["optimised, one window"][0].message
    # The default window is never longer than the flight: one window, w constant over it.
    assert cases["optimised, one window"][0].options.wrap_steps == 5


def _slice_points(slice_k, count, rng):
    points = slice_k.sample_interior(count, rng)
    points[: count // 2] = slice_k.sample_boundary(count // 2, rng)
    return points


def test_restartable_slices_hold_the_exact_step_from_any_of_their_states():
    # wrap_steps=1: every slice is one-step invariant, checked with the exact RK4 step from
    # states all over each slice (boundary and interior), not only from S_1.
    problem = ef.scenarios.dubins(n_knots=21)
    funnel = ef.sampling_sos(problem, shapes="optimized", wrap_steps=1)
    assert funnel.certified and funnel.slice_meaning == "one-step invariant"
    rng = np.random.default_rng(3)
    for k in range(problem.n_knots - 1):
        x = _slice_points(funnel.slice(k), 400, rng)
        stepped = closed_loop_step(problem.system, problem.reference, problem.K, k, x)
        assert funnel.contains(k + 1, stepped, rtol=1e-9).all(), k


def test_wrapped_slices_are_not_restartable_as_their_meaning_says():
    # The measurement: a state inside slice 50 of the default shape-optimised Dubins
    # funnel leaves slice 51 after one step (its slices are images of knot 30's slice).
    problem = ef.scenarios.dubins()
    funnel = ef.sampling_sos(problem, shapes="optimized")
    assert funnel.certified and funnel.slice_meaning == "trajectories from S1"
    x = _slice_points(funnel.slice(50), 4000, np.random.default_rng(0))
    stepped = closed_loop_step(problem.system, problem.reference, problem.K, 50, x)
    ratio = funnel.value(51, stepped) / funnel.rho[51]
    assert ratio.max() > 1.05  # measured 1.27


# ----------------------------------------------------------------------------------------
# multiplier_sos inside the contract
# ----------------------------------------------------------------------------------------

def test_multiplier_funnels_store_their_certificates_and_pass_verify(funnels):
    funnel = funnels["multiplier"]
    assert len(funnel.certificates) == funnel.n_knots - 1
    first = funnel.certificates[0]
    assert isinstance(first, ef.funnel.MultiplierCertificate)
    assert first.gram.shape == (10, 10) and first.sos_multiplier is None and first.multiplier.ndim == 1
    assert np.allclose(funnel.rho[1:], [c.level_to for c in funnel.certificates])
    report = ef.verify(funnel)
    assert report.success and report.frame["margin"].max() <= 1e-9


def test_multiplier_certificates_with_disturbances_pass_verify():
    funnel = ef.multiplier_sos(ef.scenarios.dubins(n_knots=6, wind=0.01))
    assert funnel.certificates[0].sos_multiplier is not None
    assert ef.verify(funnel).success


def test_a_multiplier_failure_hands_back_the_steps_that_certified(dubins11, monkeypatch):
    module = importlib.import_module("edlfunnel.funnel.multiplier_sos")

    solve = module._MultiplierProgram.solve
    calls = []

    def failing_at_knot_4(self, g):
        calls.append(1)
        if len(calls) == 5:
            return np.nan, np.inf, np.inf, "infeasible", 0.0, ()
        return solve(self, g)

    monkeypatch.setattr(module._MultiplierProgram, "solve", failing_at_knot_4)
    with pytest.raises(ef.CertificateError, match="step 4 -> 5") as caught:
        ef.multiplier_sos(dubins11)
    partial = caught.value.funnel
    assert caught.value.knot == 4 and partial.n_knots == 5 and len(partial.certificates) == 4
    assert partial.method == "multiplier_sos" and ef.verify(partial).success
