"""Problem segments, the partial funnel a failing solver hands back, and the parachute goal set."""

import importlib
import math

import numpy as np
import pytest

import edlfunnel as ef
from edlfunnel.models.entry import EntryModel, downrange_crossrange
from edlfunnel.scenarios import msl_entry_funnel, parachute_goal


def test_a_segment_is_the_same_problem_on_fewer_knots():
    problem = ef.scenarios.dubins(n_knots=11)
    part = problem.segment(3, 8)
    assert part.n_knots == 5
    np.testing.assert_array_equal(part.reference.x, problem.reference.x[3:8])
    np.testing.assert_array_equal(part.P, problem.P[3:8])
    assert part.system is problem.system and part.initial_set is problem.initial_set
    for start, stop in ((5, 5), (-1, 4), (0, 12), (2.5, 6)):
        with pytest.raises(ValueError, match="start|stop"):
            problem.segment(start, stop)


@pytest.mark.parametrize("shapes, deviation", [("fixed", 0.4), ("optimized", 0.6)])
def test_a_failing_forward_funnel_hands_back_the_steps_that_certified(shapes, deviation):
    # Coarse knots (0.3 s) and a large initial set: both stop part-way (optimised shapes at step 12).
    problem = ef.scenarios.dubins(n_knots=21, initial_deviation=(deviation,) * 3)
    with pytest.raises(ef.CertificateError) as caught:
        ef.sampling_sos(problem, shapes=shapes)
    error = caught.value
    partial = error.funnel
    assert error.knot >= 1 and partial is not None and partial.n_knots == error.knot + 1
    assert partial.certified and ef.verify(partial).success
    # The same as solving the segment that did certify.
    again = ef.sampling_sos(problem.segment(0, error.knot + 1), shapes=shapes)
    np.testing.assert_allclose(partial.rho, again.rho, rtol=1e-9)


def test_a_failing_backward_funnel_hands_back_the_steps_after_the_failure(monkeypatch):
    # A capped level only shortens the bisection backward, so the failure is injected:
    # step 6 -> 7 leaves its Taylor model's domain at every level.
    module = importlib.import_module("edlfunnel.funnel.sampling_sos")

    problem = ef.scenarios.dubins(n_knots=11)
    unlimited = ef.sampling_sos(problem, direction="backward", goal=1e-4)
    real_build, failing = module.build_stages, 6

    def build_with_a_broken_step(*args, **kwargs):
        stages = real_build(*args, **kwargs)

        def outside_the_domain(rho):
            raise FloatingPointError("overflow in the step's Taylor model")

        stages[failing].model = outside_the_domain
        return stages

    monkeypatch.setattr(module, "build_stages", build_with_a_broken_step)
    with pytest.raises(ef.CertificateError, match="step 6 -> 7") as caught:
        ef.sampling_sos(problem, direction="backward", goal=1e-4)
    error = caught.value
    assert error.knot == failing
    partial = error.funnel
    assert partial.n_knots == problem.n_knots - failing - 1 and partial.success and ef.verify(partial).success
    # Every step certified, but S1 is not the set these slices start from: no overall claim.
    assert not partial.certified and "initial set is not inside" in partial.message
    np.testing.assert_allclose(partial.rho, unlimited.rho[failing + 1 :], rtol=1e-9)


def test_the_parachute_goal_has_the_stated_semi_axes():
    problem = msl_entry_funnel()
    model = EntryModel()
    goal = parachute_goal(problem, downrange=5e3, crossrange=4e3, altitude=1e3)
    final = problem.reference.x[-1]
    # A deviation of 1 km in altitude alone is on the goal's boundary.
    up = np.zeros(6)
    up[0] = 1e3 / model.scaling.state_units[0]
    assert goal.value(up) == pytest.approx(1.0, rel=1e-12)
    # 5 km along the final heading (downrange), measured with the exact arc lengths.
    psi, phi = model.scaling.state_to_physical(final)[5], model.scaling.state_to_physical(final)[2]
    radius = model.planet.radius
    along = np.zeros(6)
    along[1] = 5e3 * math.cos(psi) / (radius * math.cos(phi))
    along[2] = 5e3 * math.sin(psi) / radius
    assert goal.value(along) == pytest.approx(1.0, rel=1e-9)
    before = np.array(downrange_crossrange(final, problem.reference.x[0], model))
    after = np.array(downrange_crossrange(final + along, problem.reference.x[0], model))
    assert np.linalg.norm(after - before) == pytest.approx(5e3, rel=1e-3)
    with pytest.raises(ValueError, match="semi-axis"):
        parachute_goal(problem, downrange=0.0)
