"""Remainder bounds beside the values found on the slice: the bounds hold, and the new ones are never above the old.

And the slices' geometry along the reference (:func:`along_reference`) against closed forms.
"""

import dataclasses
import math

import numpy as np
import pytest

import edlfunnel as ef
from edlfunnel.funnel.diagnostics import ALONG_REFERENCE_COLUMNS, REMAINDER_COLUMNS, along_reference, remainder_table


@pytest.fixture(scope="module")
def fixed():
    return ef.sampling_sos(ef.scenarios.dubins(n_knots=21, wind=0.02), order=3)


@pytest.fixture(scope="module")
def optimized():
    return ef.sampling_sos(ef.scenarios.dubins(n_knots=11, wind=0.02), shapes="optimized", wrap_steps=5)


@pytest.mark.parametrize("which", ["fixed", "optimized"])
def test_every_bound_is_above_what_the_exact_step_reaches(which, request):
    funnel = request.getfixturevalue(which)
    table = remainder_table(funnel, n_points=600, refine=2, compare=True, seed=3)
    assert list(table.columns) == REMAINDER_COLUMNS and len(table) == funnel.n_knots - 1
    # The exact RK4 step (simulated independently of the Taylor arithmetic) never beats its bound.
    assert np.all(table.tail_bound >= table.tail_found * (1 - 1e-9))
    measured = table.leftover_found > 100 * table.roundoff  # above the simulation's own rounding
    assert measured.mean() > 0.5
    assert np.all(table.interval_bound[measured] >= table.leftover_found[measured] * (1 - 1e-9))
    assert np.all(table.interval_ratio.isna() == ~measured)
    assert np.all(table.leftover_found > 0) and np.all(table.tail_found != 0)
    # The symbolic remainder and the scalar tail are never looser than the old forms.
    assert np.all(table.interval_bound <= table.interval_box_bound * (1 + 1e-12))
    assert np.all(table.tail_bound <= table.tail_product_bound * (1 + 1e-12))
    if which == "optimized":
        assert list(table.anchor) == [0] * 5 + [5] * 5  # windows of five knots


def test_refining_finds_at_least_what_the_points_found(fixed):
    plain = remainder_table(fixed, knots=[4], n_points=300, refine=0, seed=1)
    refined = remainder_table(fixed, knots=[4], n_points=300, refine=3, seed=1)
    assert refined.tail_found[0] >= plain.tail_found[0] and refined.leftover_found[0] >= plain.leftover_found[0]


def test_remainder_table_refuses_what_it_cannot_examine(fixed):
    problem = ef.scenarios.dubins(n_knots=11)
    with pytest.raises(ValueError, match="discrete stage"):
        remainder_table(ef.linear_ellipsoid(problem))
    with pytest.raises(ValueError, match="discrete stage"):
        remainder_table(ef.sampling_sos(problem, order=3, remainder=False))
    with pytest.raises(ValueError, match="knots must lie"):
        remainder_table(fixed, knots=[20])
    with pytest.raises(ValueError, match="n_points"):
        remainder_table(fixed, n_points=1)


def _slices_at_angle(funnel, angle, semi_axes):
    """The funnel with every slice an ellipsoid whose longest semi-axis makes ``angle`` with ẋ*_k."""
    problem = funnel.problem
    ref = problem.reference
    rng = np.random.default_rng(0)
    P = np.empty_like(funnel.P)
    for k in range(funnel.n_knots):
        velocity = problem.system.f(ref.x[k][None], ref.u[k][None])[0]
        along = velocity / np.linalg.norm(velocity)
        # an orthonormal frame whose first vector is ẋ*_k
        frame, _ = np.linalg.qr(np.column_stack([along, rng.normal(size=(3, 2))]))
        frame[:, 0] *= np.sign(frame[:, 0] @ along)
        longest = math.cos(angle) * frame[:, 0] + math.sin(angle) * frame[:, 1]
        shortest = -math.sin(angle) * frame[:, 0] + math.cos(angle) * frame[:, 1]
        axes = np.column_stack([longest, shortest, frame[:, 2]])
        P[k] = axes @ np.diag(2.0 / np.asarray(semi_axes) ** 2) @ axes.T
    return dataclasses.replace(funnel, P=P, rho=np.ones(funnel.n_knots), certified=False, guarantee="none")


@pytest.mark.parametrize("angle", [0.0, 0.3, math.pi / 2])
def test_along_reference_matches_the_closed_forms_of_an_ellipse_at_an_angle(fixed, angle):
    longest, shortest, middle = 0.5, 0.01, 0.1
    funnel = _slices_at_angle(fixed, angle, (longest, shortest, middle))
    table = along_reference(funnel)
    assert list(table.columns) == ALONG_REFERENCE_COLUMNS and len(table) == funnel.n_knots
    ref, system = funnel.problem.reference, funnel.problem.system
    speed = np.linalg.norm(system.f(ref.x, ref.u), axis=1)
    np.testing.assert_allclose(table.aspect, longest / shortest, rtol=1e-9)
    np.testing.assert_allclose(table.alignment, abs(math.cos(angle)), atol=1e-9)
    # the support of the ellipse in the direction of motion, over the speed
    support = math.hypot(longest * math.cos(angle), shortest * math.sin(angle))
    np.testing.assert_allclose(table.time_span, support / speed, rtol=1e-9)
    np.testing.assert_allclose(table.steps_spanned[:-1], table.time_span[:-1] / np.diff(ref.t), rtol=1e-12)


def test_time_span_is_the_largest_projection_of_the_slice_on_the_motion(fixed):
    # a second method: boundary points of the slice, projected on ẋ*_k
    funnel = _slices_at_angle(fixed, 0.7, (0.3, 0.02, 0.05))
    table = along_reference(funnel, knots=[3, 12])
    ref, system = funnel.problem.reference, funnel.problem.system
    for row in table.itertuples():
        velocity = system.f(ref.x[row.knot][None], ref.u[row.knot][None])[0]
        points = funnel.slice(row.knot).sample_boundary(200_000, seed=row.knot) - ref.x[row.knot]
        found = np.max(points @ velocity) / (velocity @ velocity)
        assert found <= row.time_span * (1 + 1e-9) and found >= row.time_span * (1 - 1e-3)


def test_along_reference_refuses_what_it_cannot_measure(fixed):
    with pytest.raises(ValueError, match="knots must lie"):
        along_reference(fixed, knots=[fixed.n_knots])
    with pytest.raises(ValueError, match="problem"):
        along_reference(dataclasses.replace(fixed, problem=None, certified=False, guarantee="none"))
