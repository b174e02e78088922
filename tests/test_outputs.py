"""Certified output bounds over funnel slices: closed forms for linear outputs, dense sampling for nonlinear ones."""

import numpy as np
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel.funnel import certified_output_bounds
from edlfunnel.models.entry import entry_outputs
from edlfunnel.scenarios import ENTRY_LIMITS, entry_envelope, entry_bounds, entry_output_bounds, msl_entry_funnel


@pytest.fixture(scope="module")
def linear_funnel():
    return ef.linear_ellipsoid(ef.scenarios.random_linear(seed=4, n=3, n_knots=5))


def test_a_linear_output_is_bounded_by_its_exact_extent(linear_funnel):
    x = sp.symbols("x0:3")
    c = np.array([1.0, -2.0, 0.5])
    bounds = certified_output_bounds(linear_funnel, x, {"y": sum(ci * xi for ci, xi in zip(c, x))})
    for k, row in bounds.frame.iterrows():
        exact = c @ linear_funnel.reference.x[k] + np.sqrt(2 * linear_funnel.rho[k] * c @ np.linalg.solve(
            linear_funnel.P[k], c))
        assert row.checked and row.remainder == 0
        assert exact <= row.bound <= exact + 1e-6 * max(1.0, abs(exact))
    lower = certified_output_bounds(linear_funnel, x, {"y": sum(ci * xi for ci, xi in zip(c, x))}, sense="lower")
    np.testing.assert_allclose(lower.frame["bound"] + bounds.frame["bound"], 0.0, atol=1e-6)  # x* = 0: symmetric


def test_a_nonlinear_output_bound_is_above_every_sample_and_converges_with_the_order(linear_funnel, rng):
    # Slices of radius about 1 in x0: exp(x0) is far from its Taylor polynomials there, so
    # the bound's excess over the samples is the rigorous remainder, and it shrinks with R.
    x = sp.symbols("x0:3")
    output = sp.exp(x[0]) * sp.cos(x[1]) + x[2] ** 2
    h = sp.lambdify(x, output, "numpy")
    sampled = []
    for k in range(linear_funnel.n_knots):
        slice_ = linear_funnel.slice(k)
        points = np.concatenate([slice_.sample_boundary(20_000, rng), slice_.sample_interior(20_000, rng)])
        sampled.append(h(*points.T).max())
    sampled = np.array(sampled)
    excess = {}
    for order in (2, 4):
        frame = certified_output_bounds(linear_funnel, x, {"h": output}, order=order).frame
        variation = sampled - frame["nominal"]
        assert frame["checked"].all()
        assert np.all(frame["bound"] >= sampled)
        # The polynomial part is the Taylor polynomial's maximum: within the remainder of h's.
        assert np.all(np.abs(frame["polynomial_bound"] - sampled) <= frame["remainder"] + 1e-3 * variation)
        excess[order] = ((frame["bound"] - sampled) / variation).to_numpy()
    assert np.all(excess[4] < excess[2] / 5)


def test_limits_are_reported_with_the_first_knot_that_passes_them(linear_funnel):
    x = sp.symbols("x0:3")
    bounds = certified_output_bounds(linear_funnel, x, {"y": x[0]})
    peak = bounds.frame["bound"].to_numpy()
    limit = 0.5 * (peak.min() + peak.max())
    first = int(np.flatnonzero(peak > limit)[0])
    assert bounds.first_exceedance({"y": limit}) == {"y": first}
    assert bounds.first_exceedance({"y": peak.max() + 1}) == {"y": None}
    assert "from knot" in bounds.summary({"y": limit}) and "everywhere" in bounds.summary({"y": peak.max() + 1})
    assert "guarantee" in bounds.summary({"y": limit})  # a linear ellipsoid certifies nothing about the vehicle


def test_bounds_over_an_uncertified_funnel_promise_nothing():
    # Every step certified, but with the initial set outside the first slice: the slices
    # bound only trajectories that start in F_1, so the loads over them are not a guarantee.
    problem = ef.scenarios.dubins(n_knots=11)
    funnel = ef.sampling_sos(problem, initial_level=0.5 * problem.initial_rho(), on_failure="flag")
    assert funnel.success and not funnel.certified
    x = sp.symbols("x0:3")
    bounds = certified_output_bounds(funnel, x, {"y": x[0]})
    assert bounds.success and bounds.guarantee == "none"
    assert "[guarantee: none]" in bounds.summary({"y": 1e3})
    lower = certified_output_bounds(funnel, x, {"y": x[0]}, sense="lower")
    assert "above" in lower.summary({"y": -1e3}) and "minimum" in lower.summary({"y": -1e3})


def test_bad_arguments_are_named(linear_funnel):
    x = sp.symbols("x0:3")
    with pytest.raises(ValueError, match="variables"):
        certified_output_bounds(linear_funnel, x[:2], {"y": x[0]})
    with pytest.raises(ValueError, match="sense"):
        certified_output_bounds(linear_funnel, x, {"y": x[0]}, sense="max")
    with pytest.raises(ValueError, match="knots"):
        certified_output_bounds(linear_funnel, x, {"y": x[0]}, knots=[99])
    with pytest.raises(ValueError, match="knots"):
        certified_output_bounds(linear_funnel, x, {"y": x[0]}, knots=[1.7])
    for tol in (np.inf, 0.0, np.nan):
        with pytest.raises(ValueError, match="tol"):
            certified_output_bounds(linear_funnel, x, {"y": x[0]}, tol=tol)
    with pytest.raises(ValueError, match="Taylor model"):
        certified_output_bounds(linear_funnel, x, {"y": sp.Abs(x[0])})


@pytest.mark.parametrize("output, message", [
    # A symbol that is not a variable used to raise NameError: name 'q' is not defined.
    (lambda x: x[0] + sp.Symbol("q"), r"outputs\['y'\] depends on q, which is not among variables .*substitute"),
    # Max used to reach TaylorModel and raise a TypeError from a comparison.
    (lambda x: sp.Max(x[0], 0), r"outputs\['y'\] contains Max\(0, x0\), which is not smooth.*bound h itself"),
    (lambda x: sp.Piecewise((x[0], x[1] > 0), (0, True)), r"outputs\['y'\] contains Piecewise"),
    (lambda x: sp.I * x[0], r"outputs\['y'\] contains the complex number I"),
])
def test_outputs_a_taylor_model_cannot_bound_are_refused_by_name(linear_funnel, output, message):
    x = sp.symbols("x0:3")
    with pytest.raises(ValueError, match=message):
        certified_output_bounds(linear_funnel, x, {"y": output(x)})


def test_output_variables_must_be_distinct_symbols(linear_funnel):
    x = sp.symbols("x0:3")
    with pytest.raises(TypeError, match="sympy Symbols"):
        certified_output_bounds(linear_funnel, (x[0], x[1], 2), {"y": x[0]})
    with pytest.raises(ValueError, match="distinct"):
        certified_output_bounds(linear_funnel, (x[0], x[0], x[1]), {"y": x[0]})


@pytest.fixture(scope="module")
def entry_funnel():
    return ef.linear_ellipsoid(msl_entry_funnel())


def test_entry_load_bounds_are_above_dense_samples_of_the_slice_and_w(entry_funnel, rng):
    knots = [0, 40, 80, 120]
    bounds = entry_output_bounds(entry_funnel, knots=knots)
    problem = entry_funnel.problem
    for k in knots:
        slice_ = entry_funnel.slice(k)
        x = np.concatenate([slice_.sample_boundary(4000, rng), slice_.sample_interior(4000, rng)])
        w = problem.disturbance_set.sample_boundary(8000, rng)
        sampled = entry_outputs(x, w)
        for name in ("heat_rate", "g_load", "dynamic_pressure"):
            row = bounds.frame[(bounds.frame.knot == k) & (bounds.frame.output == name)].iloc[0]
            assert row.checked
            assert sampled[name].max() <= row.bound <= row.nominal + 1.2 * (sampled[name].max() - row.nominal)
    assert set(bounds.first_exceedance(ENTRY_LIMITS)) == {"heat_rate", "g_load"}


def test_entry_state_extents_match_the_slice(entry_funnel, rng):
    bounds = entry_bounds(entry_funnel, knots=[60])
    problem = entry_funnel.problem
    k = 60
    slice_ = entry_funnel.slice(k)
    samples = slice_.sample_boundary(40_000, rng)
    envelope = entry_envelope(np.broadcast_to(samples, (problem.n_knots,) + samples.shape), entry_funnel.reference)
    t = bounds.time_s.unique()[k]
    for name in ("altitude", "speed", "flight_path", "downrange", "crossrange"):
        ours = bounds[(bounds.quantity == name) & (bounds.time_s == t)].iloc[0]
        sampled = envelope[(envelope.quantity == name) & (envelope.time_s == t)].iloc[0]
        width, sampled_width = ours.upper - ours.lower, sampled.upper - sampled.lower
        assert sampled_width <= width * (1 + 1e-3)  # boundary samples approach the extent from inside
        assert sampled_width >= 0.97 * width


def test_entry_bounds_table_has_every_quantity_with_checked_loads(entry_funnel):
    bounds = entry_bounds(entry_funnel, knots=[0, 40])
    loads = bounds[bounds.quantity.isin(["heat_rate", "g_load", "dynamic_pressure"])]
    assert len(loads) == 3 * 2 and loads.checked.all()
    assert np.all(loads.lower <= loads.nominal) and np.all(loads.nominal <= loads.upper)
    assert len(bounds) == 5 * entry_funnel.n_knots + len(loads)
    # Arc lengths are linearised, so they are not marked as rigorous; the state coordinates are.
    states = bounds[~bounds.quantity.isin(["heat_rate", "g_load", "dynamic_pressure"])]
    assert set(states.quantity[~states.checked]) == {"downrange", "crossrange"}
    with pytest.raises(ValueError, match="sense"):
        entry_bounds(entry_funnel, knots=[0], sense="lower")


def test_the_bounds_figure_draws_each_table_about_the_first_nominal(entry_funnel):
    import matplotlib

    matplotlib.use("Agg")
    from edlfunnel.entry_plotting import plot_entry_bounds

    bounds = entry_bounds(entry_funnel, loads=False)
    wider = bounds.assign(lower=bounds.nominal - 2 * (bounds.nominal - bounds.lower),
                          upper=bounds.nominal + 2 * (bounds.upper - bounds.nominal))
    fig, axes = plot_entry_bounds({"funnel": bounds, "twice": wider}, quantities=("altitude", "speed"))
    altitude = bounds[bounds.quantity == "altitude"]
    upper_line = axes.flat[0].get_lines()[0]
    np.testing.assert_allclose(upper_line.get_xdata(), altitude.time_s)
    np.testing.assert_allclose(upper_line.get_ydata(), altitude.upper - altitude.nominal)
    np.testing.assert_allclose(axes.flat[0].get_lines()[2].get_ydata(), 2 * (altitude.upper - altitude.nominal))
    assert axes.flat[0].get_ylabel() == "Δ altitude (km)" and "(m/s)" in axes.flat[1].get_ylabel()
    with pytest.raises(ValueError, match="quantity 'heat_rate'"):
        plot_entry_bounds({"funnel": bounds}, quantities=("heat_rate",))


def test_the_bounds_figure_takes_one_table_or_several(entry_funnel):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edlfunnel.entry_plotting import plot_entry_bounds

    bounds = entry_bounds(entry_funnel, loads=False)
    for tables in (bounds, [bounds, bounds]):
        fig, axes = plot_entry_bounds(tables, quantities=("altitude", "speed"))
        altitude = bounds[bounds.quantity == "altitude"]
        np.testing.assert_allclose(axes.flat[0].get_lines()[0].get_ydata(), altitude.upper - altitude.nominal)
        plt.close(fig)
    with pytest.raises(TypeError, match="DataFrame"):
        plot_entry_bounds(42)
    with pytest.raises(ValueError, match="lacks the columns"):
        plot_entry_bounds(bounds.drop(columns=["upper"]))


def test_entry_bounds_refuses_a_funnel_that_is_not_of_an_entry_problem():
    dubins = ef.linear_ellipsoid(ef.scenarios.dubins(n_knots=5))
    with pytest.raises(ValueError, match="funnel of an entry problem.*'dubins'"):
        entry_bounds(dubins)
    with pytest.raises(TypeError, match="Funnel"):
        entry_bounds(np.zeros((5, 6)))


def test_entry_bounds_in_chunks_equal_one_call_per_knot_set(entry_funnel):
    # entry_bounds bounds the loads ten knots at a time (for its progress bar); with an integer
    # seed every chunk draws the same samples, so the bounds are those of one call.
    knots = list(range(0, 121, 10))[:12]
    chunked = entry_bounds(entry_funnel, knots=knots, seed=3, progress=False)
    loads = chunked[chunked.quantity == "g_load"].upper.to_numpy()
    single = entry_output_bounds(entry_funnel, knots=knots, seed=3).frame
    np.testing.assert_allclose(loads, single[single.output == "g_load"].bound.to_numpy(), rtol=1e-12)
