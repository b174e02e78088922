"""Figures return (fig, ax), draw what the library computed, and change no global state."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.linalg import solve_continuous_lyapunov  # noqa: E402

import edlfunnel as ef  # noqa: E402
from edlfunnel import plotting  # noqa: E402


@pytest.fixture(scope="module")
def linear_funnel():
    problem = ef.scenarios.dubins(n_knots=11)
    return problem, ef.linear_ellipsoid(problem)


def test_plot_rho_scales_the_time_axis(linear_funnel):
    _, funnel = linear_funnel
    fig, ax = plotting.plot_rho(funnel, time_scale=2.0, time_label="time (2 s)")
    np.testing.assert_allclose(ax.get_lines()[0].get_xdata(), 2.0 * funnel.t)
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), funnel.rho)
    assert ax.get_xlabel() == "time (2 s)" and r"\rho_k" in ax.get_ylabel()
    plt.close(fig)
    fig, ax = plotting.plot_rho([funnel, funnel], labels=["a", "b"])
    np.testing.assert_allclose(ax.get_lines()[1].get_xdata(), funnel.t)
    assert ax.get_xlabel() == "time t (s)"
    plt.close(fig)


def test_plot_stage_slice_draws_the_slice_boundary(linear_funnel):
    problem, funnel = linear_funnel
    k, dims = 3, (0, 2)
    fig, ax = plotting.plot_stage_slice(problem, funnel, k, dims=dims, n_points=10, n_grid=21)
    outline, samples = ax.get_lines()[:2]
    ellipse = ef.Ellipsoid(problem.P[k][np.ix_(dims, dims)] / funnel.rho[k])
    for line in (outline, samples):
        points = np.column_stack([line.get_xdata(), line.get_ydata()])
        np.testing.assert_allclose(ellipse.value(points), 1.0, rtol=1e-12)
    assert len(samples.get_xdata()) == 10
    plt.close(fig)


def test_plot_region_of_attraction_draws_the_certificate_and_the_data():
    system = ef.scenarios.van_der_pol()
    S = solve_continuous_lyapunov(system.jacobians(np.zeros(2))[0].T, -np.eye(2))
    roa = ef.region_of_attraction(system, S, "multiplier")
    angles = np.linspace(0.0, np.pi, 7, endpoint=False)
    samples = ef.roa.vdot_zero_points(system, S, np.column_stack([np.cos(angles), np.sin(angles)]))
    _, orbit = ef.roa.limit_cycle(system, np.array([2.0, 0.0]), reverse=True, n_points=200)
    t = np.linspace(0.0, 4.0, 81)
    starts = roa.ellipsoid.sample_boundary(3, seed=0)
    trajectories = [ef.rollout(system, x0, t, np.zeros((t.size, 0))).x for x0 in starts]
    fig, ax = plotting.plot_region_of_attraction(system, [roa], samples=samples, trajectories=trajectories,
                                                 orbit=orbit)
    assert ax.figure is fig
    lines = {line.get_label(): line for line in ax.get_lines()}
    # The true boundary and the certified ellipse {xᵀ S x = ρ}, as drawn.
    drawn_orbit = lines["true boundary (limit cycle)"].get_xydata()
    np.testing.assert_allclose(drawn_orbit, orbit)
    ellipse = next(line for label, line in lines.items() if label.startswith("multiplier SOS"))
    np.testing.assert_allclose(roa.value(ellipse.get_xydata()), roa.rho, rtol=1e-12)
    assert f"{roa.rho:.4f}" in ellipse.get_label()
    # The samples, which lie on V̇ = 0, and every trajectory from its starting point.
    scatter = ax.collections[-1]
    np.testing.assert_allclose(scatter.get_offsets(), samples)
    np.testing.assert_allclose(ef.roa.lyapunov_derivative(system, S, samples), 0.0, atol=1e-9)
    paths = [line.get_xydata() for line in ax.get_lines() if line.get_color() == "C2" and len(line.get_xdata()) > 1]
    assert len(paths) == 3
    for path, trajectory in zip(paths, trajectories):
        np.testing.assert_allclose(path, trajectory)
    # Every trajectory starts on the certified boundary and ends closer to the origin.
    assert all(roa.value(tr[-1]) < roa.value(tr[0]) for tr in trajectories)
    # The V̇ = 0 contour of the first region: its vertices lie on the curve (to the grid's accuracy).
    vertices = np.concatenate([path.vertices for path in ax.collections[0].get_paths()])
    vdot_scale = np.abs(ef.roa.lyapunov_derivative(system, S, drawn_orbit)).max()
    assert np.abs(ef.roa.lyapunov_derivative(system, S, vertices)).max() < 1e-3 * vdot_scale
    # Dimensionless states of the oscillator, and a legend entry for every kind of artist.
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("$x_1$", "$x_2$")
    assert len(ax.get_legend().get_texts()) == 5
    plt.close(fig)


def test_plotting_changes_no_global_style():
    before = dict(plt.rcParams)
    with plotting.plot_style():
        assert plt.rcParams["axes.grid"]
    assert dict(plt.rcParams) == before


def test_stage_derivative_of_small_deviations_is_the_linearised_quadratic_form():
    # V̇_k(x̄) → x̄ᵀ [½ (P_{k+1} − P_k)/Δt + ½ (A_clᵀ P_k + P_k A_cl)] x̄ as x̄ → 0.
    problem = ef.scenarios.dubins(n_knots=11)
    k = 4
    A, B, _ = problem.system.jacobians(problem.reference.x[k], problem.reference.u[k])
    closed = A - B @ problem.K[k]
    dt = problem.t[k + 1] - problem.t[k]
    M = 0.5 * (problem.P[k + 1] - problem.P[k]) / dt + 0.5 * (closed.T @ problem.P[k] + problem.P[k] @ closed)
    xbar = 1e-6 * np.random.default_rng(0).standard_normal((20, 3))
    np.testing.assert_allclose(ef.funnel.diagnostics.stage_derivative(problem, k, xbar), np.einsum("mi,ij,mj->m", xbar, M, xbar),
                               rtol=1e-4)


def test_shadows_and_tube_are_labelled_from_the_state_names(linear_funnel):
    problem, funnel = linear_funnel
    trajectories = np.broadcast_to(problem.reference.x[:, None, :], (problem.n_knots, 3, 3))
    fig, ax = plotting.plot_shadows(funnel, dims=(0, 2), trajectories=trajectories, units=("m", "rad"))
    assert ax.get_xlabel() == "$x$ (m)" and ax.get_ylabel() == r"$\theta$ (rad)"
    assert {"funnel slices", "reference", "3 simulated trajectories"} <= {t.get_text() for t in ax.get_legend().get_texts()}
    plt.close(fig)
    fig, ax = plotting.plot_tube(funnel, trajectories=trajectories, units=("m", "m", "rad"))
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("$x$ (m)", "$y$ (m)", r"$\theta$ (rad)")
    assert [t.get_text() for t in ax.get_legend().get_texts()][0] == "funnel slices"
    plt.close(fig)
    with pytest.raises(ValueError, match="units"):
        plotting.state_labels(funnel, (0, 1), units=("m",))


def test_a_failed_funnel_is_drawn_and_described(linear_funnel):
    problem, funnel = linear_funnel
    partial = ef.linear_ellipsoid(problem.segment(0, 5))
    error = ef.CertificateError("step 4 -> 5: the remainder bound adds 2 to the model's level 1: the slice has "
                                "left the region where the order-r model describes the step", knot=4, funnel=partial)
    text = plotting.describe_certificate_error(error, problem=problem)
    assert text.startswith("The funnel is not certified: step 4 → 5 (t = ")
    assert "The 4 steps before it hold" in text and "a higher Taylor order" in text
    fig, ax = plotting.plot_certificate_error(error, problem=problem)
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), partial.rho)
    assert ax.get_xlim() == (problem.t[0], problem.t[-1])
    assert any("not certified" in t.get_text() for t in ax.get_legend().get_texts())
    plt.close(fig)


def test_plot_rho_refuses_funnels_of_different_shapes_and_the_radius_plot_takes_them():
    problem = ef.scenarios.dubins(n_knots=21)
    fixed = ef.sampling_sos(problem)
    wider = ef.funnel.linear_ellipsoid(problem)
    plotting.plot_rho([fixed, wider])  # the same P_k: levels compare
    plt.close("all")
    reshaped = ef.Funnel(t=fixed.t, rho=fixed.rho, P=2.0 * fixed.P, reference=fixed.reference, method="linear_ellipsoid",
                         certified=False, guarantee="none", success=True, message="", options=None)
    with pytest.raises(ValueError, match="plot_equivalent_radius"):
        plotting.plot_rho([fixed, reshaped])
    fig, ax = plotting.plot_equivalent_radius([fixed, reshaped])
    lines = ax.get_lines()
    np.testing.assert_allclose(lines[0].get_ydata(), fixed.equivalent_radius())
    # doubling P at the same level shrinks every semi-axis by √2
    np.testing.assert_allclose(lines[1].get_ydata(), fixed.equivalent_radius() / np.sqrt(2.0), rtol=1e-12)
    plt.close(fig)
