import math

import numpy as np
import pytest

from edlfunnel import Ellipsoid


@pytest.fixture
def ellipsoid(rng):
    A = rng.standard_normal((3, 3))
    return Ellipsoid(A @ A.T + np.eye(3), center=rng.standard_normal(3))


def test_boundary_samples_lie_on_the_boundary(ellipsoid, rng):
    np.testing.assert_allclose(ellipsoid.value(ellipsoid.sample_boundary(100, rng)), 1.0, rtol=1e-12)


def test_interior_samples_are_uniform(ellipsoid, rng):
    # The fraction inside the half-level set {V <= 1/4} (semi-axes halved) is 2^-n.
    points = ellipsoid.sample_interior(40_000, rng)
    assert np.all(ellipsoid.contains(points))
    fraction = np.mean(ellipsoid.value(points) <= 0.25)
    assert abs(fraction - 1 / 8) < 0.01


def test_volume_matches_closed_form():
    semi_axes = np.array([1.0, 2.0, 3.0])
    ellipsoid = Ellipsoid(np.diag(2.0 / semi_axes**2))
    assert math.isclose(ellipsoid.volume(), 4 / 3 * math.pi * 6.0, rel_tol=1e-12)


def test_projection_is_the_shadow(ellipsoid, rng):
    shadow = ellipsoid.project([0, 2])
    points = ellipsoid.sample_boundary(20_000, rng)[:, [0, 2]]
    assert np.all(shadow.value(points) <= 1 + 1e-12)
    assert np.max(shadow.value(points)) > 0.995  # the shadow is tight


def test_scaled_is_a_sublevel_set(ellipsoid, rng):
    points = ellipsoid.sample_boundary(10, rng)
    np.testing.assert_allclose(ellipsoid.scaled(4.0).value(ellipsoid.center + (points - ellipsoid.center) * 2), 1.0)


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="square"):
        Ellipsoid(np.ones((2, 3)))
    with pytest.raises(ValueError, match="symmetric"):
        Ellipsoid(np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="positive definite"):
        Ellipsoid(np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="NaN"):
        Ellipsoid(np.diag([1.0, np.nan]))
    with pytest.raises(ValueError, match="center must have shape"):
        Ellipsoid(np.eye(2), center=np.zeros(3))
