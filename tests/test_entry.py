"""Tests of the Mars entry model (edlfunnel.models.entry) and the MSL scenario."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import edlfunnel as ef
from edlfunnel.models.atmosphere import MARS_BIEXPONENTIAL, fit_biexponential, glenn_mars_density
from edlfunnel.models.entry import (
    EntryModel,
    downrange_crossrange,
    entry_outputs,
    entry_profile,
    entry_state,
    entry_system,
    longitude_latitude,
    slice_footprint,
)
from edlfunnel.models.mars import MARS
from edlfunnel.models.msl import MSL
from edlfunnel.scenarios import (
    MSLEntrySpec,
    compute_msl_reference,
    load_msl_reference,
    msl_comparison_table,
    msl_entry,
)

MODEL = EntryModel()
SCALE = MODEL.scaling


@pytest.fixture(scope="module")
def system():
    return entry_system(MODEL)


@pytest.fixture(scope="module")
def reference():
    return load_msl_reference()[0]


def _miss_m(x, x_ref):
    """Position miss (radial, along-longitude arc, along-latitude arc), m."""
    p, q = SCALE.state_to_physical(x), SCALE.state_to_physical(x_ref)
    return np.array([p[0] - q[0], MARS.radius * (p[1] - q[1]), MARS.radius * (p[2] - q[2])])


def test_jacobians_match_finite_differences(system, rng):
    x = entry_state(45e3, 4200.0, math.radians(-8.0), heading=0.2, longitude=0.1, latitude=0.05)
    u, w = np.array([0.9]), np.array([0.1, 0.02])
    A, B, E = system.jacobians(x, u, w)
    eps = 1e-7
    for i in range(6):
        e = np.zeros(6)
        e[i] = eps * max(1.0, abs(x[i]))
        fd = (system.f(x + e, u, w) - system.f(x - e, u, w)) / (2 * e[i])
        np.testing.assert_allclose(A[:, i], fd, rtol=1e-5, atol=1e-6)
    fd_u = (system.f(x, u + eps, w) - system.f(x, u - eps, w)) / (2 * eps)
    np.testing.assert_allclose(B[:, 0], fd_u, rtol=1e-5, atol=1e-6)
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        fd_w = (system.f(x, u, w + e) - system.f(x, u, w - e)) / (2 * eps)
        np.testing.assert_allclose(E[:, j], fd_w, rtol=1e-5, atol=1e-6)


def test_scaled_and_si_systems_agree():
    si = EntryModel(scaled=False)
    x_si = np.array([MARS.radius + 40e3, 0.1, 0.02, 3000.0, -0.1, 0.3])
    u, w = np.array([0.5]), np.array([0.1, 0.0])
    f_si = entry_system(si).f(x_si, u, w)
    f_sc = entry_system(MODEL).f(SCALE.state_to_scaled(x_si), u, w)
    np.testing.assert_allclose(SCALE.state_to_physical(f_sc) / SCALE.time, f_si, rtol=1e-12)


def test_vacuum_flight_matches_cartesian_rotating_frame(system):
    """With zero density (w_rho = -1) Vinh's equations are two-body motion seen from the rotating planet."""
    x0 = entry_state(200e3, 3400.0, math.radians(10.0), heading=math.radians(35.0), latitude=0.3)
    w = np.array([-1.0, 0.0])
    t_end = 600.0 / SCALE.time
    sol = solve_ivp(lambda t, x: system.f(x, np.zeros(1), w), (0, t_end), x0, rtol=1e-11, atol=1e-13)
    xf = SCALE.state_to_physical(sol.y[:, -1])

    def to_cartesian(state):
        r, th, ph, v, ga, ps = state
        up = np.array([np.cos(ph) * np.cos(th), np.cos(ph) * np.sin(th), np.sin(ph)])
        east = np.array([-np.sin(th), np.cos(th), 0.0])
        north = np.cross(up, east)
        vel = v * (np.sin(ga) * up + np.cos(ga) * (np.cos(ps) * east + np.sin(ps) * north))
        return np.concatenate([r * up, vel])

    omega = np.array([0.0, 0.0, MARS.rotation_rate])

    def rotating_two_body(t, s):
        r, v = s[:3], s[3:]
        acc = -MARS.mu * r / np.linalg.norm(r) ** 3 - 2 * np.cross(omega, v) - np.cross(omega, np.cross(omega, r))
        return np.concatenate([v, acc])

    ref = solve_ivp(rotating_two_body, (0, 600.0), to_cartesian(SCALE.state_to_physical(x0)), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(to_cartesian(xf)[:3], ref.y[:3, -1], atol=1.0)  # metres over 600 s
    np.testing.assert_allclose(to_cartesian(xf)[3:], ref.y[3:, -1], atol=1e-3)  # m/s


@pytest.fixture(scope="module")
def ballistic():
    """Non-rotating, zero-lift entry, integrated accurately in SI units."""
    model = EntryModel(vehicle=dataclasses.replace(MSL, cl1=0.0), rotating=False, scaled=False)
    sys = entry_system(model)
    x0 = entry_state(125e3, 5845.0, math.radians(-30.0), model=model)
    event = lambda t, x: x[0] - MARS.radius - 1e3  # noqa: E731
    event.terminal = True
    sol = solve_ivp(lambda t, x: sys.f(x, np.zeros(1)), (0, 400.0), x0, events=event, rtol=1e-10, atol=1e-8,
                    dense_output=True)
    t = np.linspace(0, sol.t[-1], 4001)
    return model, t, sol.sol(t).T


def test_ballistic_energy_balance(ballistic):
    """d/dt (V²/2 − μ/r) = −D V exactly on a non-rotating planet."""
    model, t, x = ballistic
    energy = 0.5 * x[:, 3] ** 2 - MARS.mu / x[:, 0]
    out = entry_outputs(x, model=model)
    drag_power = out["dynamic_pressure"] * MSL.reference_area * MSL.drag_coefficient / MSL.mass * x[:, 3]
    work = np.concatenate([[0], np.cumsum(0.5 * (drag_power[1:] + drag_power[:-1]) * np.diff(t))])
    np.testing.assert_allclose(energy - energy[0], -work, rtol=0, atol=1e-5 * abs(energy[-1] - energy[0]))


def test_ballistic_speed_follows_allen_eggers(ballistic):
    """Allen–Eggers: V = V_e exp(−ρ(h) H / (2 β sin|γ_e|)), gravity neglected (AllenEggers1958)."""
    model, t, x = ballistic
    atm, beta = model.atmosphere, MSL.ballistic_coefficient
    rho = atm.density(x[:, 0] - MARS.radius)
    v_ae = x[0, 3] * np.exp(-rho * atm.scale_height / (2 * beta * math.sin(math.radians(30.0))))
    fast = v_ae > 0.5 * x[0, 3]
    assert fast.sum() > 100
    np.testing.assert_allclose(x[fast, 3], v_ae[fast], rtol=0.03)
    # and the peak deceleration against a_max = V_e² sin|γ_e| / (2 e H)
    a_max = x[0, 3] ** 2 * math.sin(math.radians(30.0)) / (2 * math.e * atm.scale_height)
    g_peak = entry_outputs(x, model=model)["g_load"].max() * 9.80665
    assert g_peak == pytest.approx(a_max, rel=0.05)


def test_biexponential_fit_reproduces_constants():
    fit = fit_biexponential()
    for name in ("surface_density_1", "scale_height_1", "surface_density_2", "scale_height_2"):
        assert getattr(fit, name) == pytest.approx(getattr(MARS_BIEXPONENTIAL, name), rel=1e-3)
    h = np.linspace(0, 125e3, 26)
    np.testing.assert_allclose(np.log(MARS_BIEXPONENTIAL.density(h)), np.log(glenn_mars_density(h)), atol=0.025)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(altitude=-10.0), "altitude"),
        (dict(speed=float("nan")), "speed"),
        (dict(flight_path=math.radians(95.0)), "flight-path"),
        (dict(speed=-1.0), "speed"),
    ],
)
def test_entry_state_rejects_bad_input(kwargs, match):
    args = dict(altitude=125e3, speed=5845.0, flight_path=-0.27)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        entry_state(**args)


def test_entry_profile_rejects_states_below_ground(reference):
    bad = ef.Trajectory(reference.t, reference.x * np.array([0.9, 1, 1, 1, 1, 1]), reference.u)
    with pytest.raises(ValueError, match="trajectory.x has a negative altitude"):
        entry_profile(bad)


def test_reference_meets_target_and_constraints(reference):
    spec = MSLEntrySpec()
    prof = entry_profile(reference)
    assert list(prof.columns[:11]) == [
        "time_s", "altitude_km", "speed_kmps", "flight_path_deg", "heading_deg", "bank_deg",
        "heat_rate_W_cm2", "g_load", "dynamic_pressure_kPa", "downrange_km", "crossrange_km"]
    final = prof.iloc[-1]
    assert abs(final.altitude_km - 10.0) < 1.0
    assert abs(final.downrange_km - 632.0) < 1.0 and abs(final.crossrange_km - 8.0) < 1.0
    target = spec.target_state()
    assert np.linalg.norm(_miss_m(np.r_[target, reference.x[-1, 3:]], reference.x[-1])) < 1e3
    assert prof.heat_rate_W_cm2.max() <= spec.heat_rate_max / 1e4 + 1e-6
    assert prof.g_load.max() <= spec.g_load_max + 1e-6
    assert np.abs(prof.bank_deg).max() <= math.degrees(spec.bank_max) + 1e-6
    rate = np.abs(np.diff(prof.bank_deg.to_numpy()[:-1])) / np.diff(prof.time_s.to_numpy()[:-1])
    assert rate.max() <= math.degrees(spec.bank_rate_max) + 1e-6
    # dynamically consistent with the lead's rollout
    roll = ef.rollout(entry_system(MODEL), reference.x[0], reference.t, reference.u)
    np.testing.assert_allclose(roll.x, reference.x, rtol=0, atol=1e-10)
    table = msl_comparison_table(prof)
    assert list(table.columns) == ["this reference", "MSL as flown (Way et al. 2013)"]
    assert 200 < table.loc["entry to parachute (s)", "this reference"] < 320
    assert 8 < table.loc["peak deceleration (Earth g)", "this reference"] < 15


def test_msl_entry_problem_and_closed_loop_rejects_dispersion(reference):
    problem = msl_entry()
    assert isinstance(problem, ef.FunnelProblem)
    assert problem.P.shape == (121, 6, 6) and problem.K.shape == (121, 1, 6)
    assert problem.disturbance_set.dim == 2
    dx = np.array([2e3 / SCALE.length, 2e3 / MARS.radius, 0.0, 5.0 / SCALE.speed, math.radians(0.1),
                   math.radians(0.1)])
    x0 = reference.x[0] + dx
    closed = ef.simulate_closed_loop(problem.system, reference, problem.K, x0[None])[-1, 0]
    open_ = ef.rollout(problem.system, x0, reference.t, reference.u).x[-1]
    miss_closed = np.linalg.norm(_miss_m(closed, reference.x[-1]))
    miss_open = np.linalg.norm(_miss_m(open_, reference.x[-1]))
    assert miss_closed < 0.2 * miss_open
    assert miss_closed < 2e3


def test_msl_entry_rejects_bad_tolerances():
    with pytest.raises(ValueError, match="initial_deviation"):
        msl_entry(initial_deviation=(1.0, -1.0, 1.0, 1.0, 1.0, 1.0))


def test_unreachable_target_raises():
    with pytest.raises(ValueError, match="target_downrange"):
        compute_msl_reference(MSLEntrySpec(target_downrange=2000e3))


@pytest.mark.slow
def test_recomputed_reference_matches_cache(reference):
    result = compute_msl_reference()
    assert result.report.success
    np.testing.assert_allclose(result.trajectory.x, reference.x, atol=1e-6)


def test_active_heat_rate_limit_is_met():
    """At 58 W/cm² (below the unconstrained 59.6) the heat-rate constraint becomes active."""
    spec = dataclasses.replace(MSLEntrySpec(), heat_rate_max=58e4)
    result = compute_msl_reference(spec)
    prof = entry_profile(result.trajectory)
    assert result.report.success
    assert prof.heat_rate_W_cm2.max() == pytest.approx(58.0, abs=1e-3)
    assert abs(prof.downrange_km.iloc[-1] - 632.0) < 1.0 and abs(prof.altitude_km.iloc[-1] - 10.0) < 1.0


def test_entry_outputs_takes_the_state_first_and_still_accepts_the_old_order(ballistic):
    model, _, x = ballistic
    w = np.array([0.1, 0.0])
    new = entry_outputs(x[:5], w, model=model, gradient=True)
    with pytest.warns(DeprecationWarning, match="entry_outputs"):
        old = entry_outputs(model, x[:5], w, gradient=True)
    for key in new[0]:
        np.testing.assert_array_equal(old[0][key], new[0][key])
        np.testing.assert_array_equal(old[1][key], new[1][key])
    with pytest.warns(DeprecationWarning):
        nominal = entry_outputs(model, x[:5])
    np.testing.assert_array_equal(nominal["g_load"], entry_outputs(x[:5], model=model)["g_load"])


def test_longitude_latitude_inverts_downrange_crossrange(rng):
    origin = entry_state(125e3, 5845.0, -0.27, heading=0.4, longitude=0.2, latitude=-0.3)
    down, cross = rng.uniform(0, 1500e3, 20), rng.uniform(-100e3, 100e3, 20)
    theta, phi = longitude_latitude(down, cross, origin)
    x = np.repeat(origin[None], 20, axis=0)
    x[:, 1], x[:, 2] = theta, phi
    back = downrange_crossrange(x, origin)
    np.testing.assert_allclose(back[0], down, rtol=0, atol=1e-6)  # m
    np.testing.assert_allclose(back[1], cross, rtol=0, atol=1e-6)


def test_target_state_is_at_the_specified_range_and_altitude():
    spec = MSLEntrySpec()
    r, theta, phi = spec.target_state()
    x = spec.initial_state().copy()
    x[0], x[1], x[2] = r, theta, phi
    down, cross = downrange_crossrange(x, spec.initial_state())
    assert down == pytest.approx(632e3, abs=1e-6) and cross == pytest.approx(8e3, abs=1e-6)
    assert SCALE.state_to_physical(x)[0] - MARS.radius == pytest.approx(10e3, abs=1e-6)


def test_slice_footprint_of_a_small_set_surrounds_its_center(reference):
    origin = reference.x[0]
    center = reference.x[-1]
    semi = np.array([1e3 / SCALE.length, 1e3 / MARS.radius, 1e3 / MARS.radius, 1.0 / SCALE.speed, 1e-4, 1e-4])
    footprint = slice_footprint(ef.Ellipsoid(np.diag(2.0 / semi**2), center), origin, n_boundary=2000)
    assert footprint.shape[1] == 2 and np.array_equal(footprint[0], footprint[-1])
    middle = np.array(downrange_crossrange(center, origin))
    # The outline is about +-1 km around the center in both directions (semi-axes of 1 km).
    extent = np.abs(footprint - middle).max(axis=0)
    assert np.all(extent > 0.9e3) and np.all(extent < 1.1e3)
    with pytest.raises(ValueError, match="dimension 6"):
        slice_footprint(ef.Ellipsoid(np.eye(2)), origin)
