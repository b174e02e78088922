"""The entry's figures draw what the library computed, in the units their axes name."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.path import Path  # noqa: E402

import edlfunnel as ef  # noqa: E402
from edlfunnel import entry_plotting  # noqa: E402
from edlfunnel.models.entry import EntryModel, downrange_crossrange, entry_profile, slice_footprint  # noqa: E402

MODEL = EntryModel()


@pytest.fixture(scope="module")
def entry_funnel():
    return ef.linear_ellipsoid(ef.scenarios.msl_entry_funnel())


def test_the_support_outline_of_a_linear_image_is_its_exact_ellipse(rng):
    M = np.diag([2.0, 8.0, 0.5])
    ellipsoid = ef.Ellipsoid(M, np.array([1.0, -1.0, 0.5]))
    J = rng.standard_normal((2, 3))
    outline = entry_plotting._support_outline(ellipsoid, lambda x: x @ J.T, 200)
    image = ef.Ellipsoid(np.linalg.inv(J @ np.linalg.inv(M) @ J.T), J @ ellipsoid.center)  # the exact image
    np.testing.assert_allclose(image.value(outline), 1.0, rtol=1e-6)


def test_the_profile_panels_are_the_profile_columns_with_the_limits():
    profile = entry_profile(ef.scenarios.load_msl_reference()[0], MODEL)
    limits = {"heat": 70.0, "g": 13.0, "bank": 150.0, "altitude": 10.0}
    fig, axes = entry_plotting.plot_entry_profile(profile, limits=limits, label="reference")
    assert axes.shape == (2, 3)
    for ax, column in zip(axes.flat, ("altitude_km", "speed_kmps", "flight_path_deg", "bank_deg",
                                      "heat_rate_W_cm2", "g_load")):
        line = ax.get_lines()[0]
        np.testing.assert_array_equal(line.get_xdata(), profile.time_s)
        np.testing.assert_array_equal(line.get_ydata(), profile[column])
    horizontal = {ax.get_ylabel(): sorted(line.get_ydata()[0] for line in ax.get_lines()[1:]) for ax in axes.flat}
    assert horizontal["altitude (km)"] == [10.0] and horizontal["bank angle (deg)"] == [-150.0, 150.0]
    assert horizontal["stagnation heat rate (W/cm²)"] == [70.0] and horizontal["sensed deceleration (Earth g)"] == [13.0]
    # Overlaid on given axes: a second profile adds one line per panel and no new figure.
    again, same = entry_plotting.plot_entry_profile(profile, axes=axes)
    assert again is fig and all(len(ax.get_lines()) == len(horizontal[ax.get_ylabel()]) + 2 for ax in same.flat)
    plt.close(fig)


def test_the_footprint_encloses_the_image_of_the_slice_boundary_about_the_reference(entry_funnel):
    reference = entry_funnel.reference
    end_points = np.broadcast_to(reference.x[:, None, :], (reference.n_knots, 4, 6))
    fig, ax = entry_plotting.plot_footprint(entry_funnel, trajectories=end_points, model=MODEL, labels=["funnel"])
    monte_carlo, outline, marker = ax.get_lines()
    np.testing.assert_allclose(monte_carlo.get_xydata(), 0.0, atol=1e-9)  # end points drawn about the reference
    assert tuple(marker.get_xydata()[0]) == (0.0, 0.0)
    center = np.array(downrange_crossrange(reference.x[-1], reference.x[0], MODEL))
    hull = (slice_footprint(entry_funnel.slice(-1), reference.x[0], MODEL, n_boundary=2000) - center) / 1e3
    # The hull of random boundary images lies inside the smooth outline (nearly linear map),
    # whose extents are those of the linearised arc lengths over the slice (entry_bounds).
    assert Path(outline.get_xydata()).contains_points(0.999 * hull).all()
    bounds = ef.scenarios.entry_bounds(entry_funnel, MODEL, loads=False)
    last = bounds[bounds.time_s == bounds.time_s.max()].set_index("quantity")
    np.testing.assert_allclose(np.ptp(outline.get_xydata(), axis=0),
                               (last.upper - last.lower)[["downrange", "crossrange"]], rtol=1e-4)
    assert "km" in ax.get_xlabel() and [t.get_text() for t in ax.get_legend().get_texts()] == [
        "Monte Carlo", "funnel", "reference"]
    plt.close(fig)
