"""Monte Carlo in chunks: layout-independent seeds, merging, Dask clusters and lost workers."""

import dataclasses
import importlib
import os
import signal
import threading
import time

import numpy as np
import pytest
import sympy as sp

import edlfunnel as ef
from edlfunnel.funnel import MonteCarloOptions
from edlfunnel.funnel.monte_carlo import BLOCK_SIZE, TRAJECTORY_LIMIT, monte_carlo

distributed = pytest.importorskip("distributed")

#: The module itself (``edlfunnel.funnel.monte_carlo`` is the function of that name).
mc_module = importlib.import_module("edlfunnel.funnel.monte_carlo")


def local_cluster():
    # Two worker processes, as on a real cluster (the problem and results are pickled both
    # ways). No dashboard (it needs bokeh), and the scheduler's small HTTP endpoint on a
    # free local port, so that another cluster on this machine holding 8787 is no warning.
    return distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


@pytest.fixture(scope="module")
def problem():
    return ef.scenarios.dubins(n_knots=11, wind=0.1)


@pytest.fixture(scope="module")
def client():
    with local_cluster() as cluster:
        with distributed.Client(cluster) as client:
            yield client


def assert_same_run(a, b):
    np.testing.assert_array_equal(a.rho, b.rho)
    np.testing.assert_array_equal(a.diagnostics["argmax_trajectory"], b.diagnostics["argmax_trajectory"])
    if a.trajectories is not None or b.trajectories is not None:
        np.testing.assert_array_equal(a.trajectories, b.trajectories)


def test_the_chunk_size_does_not_change_any_trajectory(problem):
    one = monte_carlo(problem, n_trajectories=5_500, seed=1)
    for chunk_size in (1, 1_000, 2_000, 2_500, 5_500, 10**6):
        assert_same_run(one, monte_carlo(problem, n_trajectories=5_500, seed=1, chunk_size=chunk_size))


def test_levels_and_argmax_are_those_of_the_kept_trajectories(problem):
    funnel = monte_carlo(problem, n_trajectories=3_000, seed=2, chunk_size=1_000)
    values = np.array([funnel.value(k, funnel.trajectories[k]) for k in range(funnel.n_knots)])
    assert funnel.trajectories.shape == (11, 3_000, 3)
    np.testing.assert_allclose(funnel.rho, values.max(axis=1), rtol=1e-14)
    np.testing.assert_array_equal(funnel.diagnostics["argmax_trajectory"], values.argmax(axis=1))
    assert (funnel.diagnostics["trajectories"] == 3_000).all() and funnel.diagnostics["samples"].isna().all()
    assert funnel.method == "monte_carlo" and funnel.guarantee == "none" and not funnel.certified
    assert dict(funnel.timing) == {"total": funnel.timing["total"], "solver": 0.0, "stages": funnel.timing["total"]}


def test_the_trajectory_count_is_called_n_trajectories(problem):
    # n_samples is the SOS solvers' sample count; Monte Carlo counts trajectories.
    assert MonteCarloOptions().n_trajectories == 10_000 and "n_samples" not in MonteCarloOptions.__dataclass_fields__
    with pytest.raises(TypeError, match="unknown option.*n_samples.*n_trajectories"):
        monte_carlo(problem, n_samples=100)
    with pytest.raises(ValueError, match="n_trajectories"):
        MonteCarloOptions(n_trajectories=1)


def test_a_trajectory_depends_on_its_block_only(problem):
    # Trajectory i comes from block i // BLOCK_SIZE: a longer run extends a shorter one.
    short = monte_carlo(problem, n_trajectories=BLOCK_SIZE, seed=3)
    long = monte_carlo(problem, n_trajectories=3 * BLOCK_SIZE + 17, seed=3, chunk_size=2 * BLOCK_SIZE)
    np.testing.assert_array_equal(long.trajectories[:, :BLOCK_SIZE], short.trajectories)
    assert not np.array_equal(long.trajectories[:, BLOCK_SIZE:2 * BLOCK_SIZE], short.trajectories)


def test_the_seed_record_repeats_the_run(problem):
    again = monte_carlo(problem, n_trajectories=2_000, seed=4)
    assert again.seed == 4
    assert_same_run(again, monte_carlo(problem, n_trajectories=2_000, seed=again.seed, chunk_size=1_000))
    fresh = monte_carlo(problem, n_trajectories=2_000, seed=None, keep_trajectories=False)
    assert isinstance(fresh.seed, int)
    assert_same_run(fresh, monte_carlo(problem, n_trajectories=2_000, seed=fresh.seed, keep_trajectories=False))
    assert not np.array_equal(fresh.rho, again.rho)


def test_a_generator_seed_is_recorded_and_advanced(problem):
    generator = np.random.default_rng(5)
    first = monte_carlo(problem, n_trajectories=2_000, seed=generator)
    assert isinstance(first.seed, dict)
    assert_same_run(first, monte_carlo(problem, n_trajectories=2_000, seed=first.seed, chunk_size=1_000))
    assert_same_run(first, monte_carlo(problem, n_trajectories=2_000, seed=np.random.default_rng(5)))
    # The generator moved on: the next call draws new trajectories.
    second = monte_carlo(problem, n_trajectories=2_000, seed=generator)
    assert second.seed != first.seed and not np.array_equal(second.rho, first.rho)


def test_keeping_too_many_trajectories_is_refused_before_any_work(problem, monkeypatch):
    # "Before any work": the refusal comes before the first random draw of the run, which a
    # run that is accepted reaches (and stops at, here).
    class Started(Exception):
        pass

    def no_work(seed):
        raise Started

    monkeypatch.setattr(mc_module, "_root_sequence", no_work)
    states = 11 * 3 * 8  # bytes kept per trajectory: 11 knots of 3 float64 states
    largest = TRAJECTORY_LIMIT // states
    with pytest.raises(Started):
        monte_carlo(problem, n_trajectories=largest)  # exactly at the limit: accepted
    with pytest.raises(ValueError, match=rf"would keep 11 x {largest + 1} x 3 float64 states"):
        monte_carlo(problem, n_trajectories=largest + 1)
    with pytest.raises(ValueError, match=r"11 x 1000000000 x 3 float64 states \(264\.0 GB, above the 2\.1 GB limit\): "
                                         r"pass keep_trajectories=False"):
        monte_carlo(problem, n_trajectories=10**9)
    with pytest.raises(Started):
        monte_carlo(problem, n_trajectories=10**9, keep_trajectories=False)  # the levels alone need no memory


def test_a_client_that_is_not_a_dask_client_is_refused(problem):
    with pytest.raises(TypeError, match="client"):
        monte_carlo(problem, n_trajectories=100, client="tcp://localhost:8786")


def test_a_local_cluster_gives_the_same_result(problem, client):
    here = monte_carlo(problem, n_trajectories=5_500, seed=6)
    for chunk_size in (None, 1_000, 3_000):
        there = monte_carlo(problem, n_trajectories=5_500, seed=6, client=client, chunk_size=chunk_size)
        assert_same_run(here, there)
        assert there.seed == 6 and "Dask" in there.message
    generator_here = monte_carlo(problem, n_trajectories=2_000, seed=np.random.default_rng(8), keep_trajectories=False)
    generator_there = monte_carlo(problem, n_trajectories=2_000, seed=np.random.default_rng(8), client=client,
                                  keep_trajectories=False, chunk_size=1_000)
    assert_same_run(generator_here, generator_there)
    assert generator_there.seed == generator_here.seed


def test_the_entry_gives_the_same_levels_on_a_cluster(client):
    # The entry model (trigonometry, exponential atmosphere) through pickling, in pieces.
    entry = ef.scenarios.msl_entry_funnel()
    here = monte_carlo(entry, n_trajectories=2_500, seed=9, keep_trajectories=False)
    there = monte_carlo(entry, n_trajectories=2_500, seed=9, keep_trajectories=False, client=client, chunk_size=1_000)
    assert_same_run(here, there)


def test_a_worker_killed_mid_run_is_replaced_and_the_result_is_complete(problem, client):
    expected = monte_carlo(problem, n_trajectories=60_000, seed=10, keep_trajectories=False)
    pids = client.run(os.getpid)
    victim_address, victim = sorted(pids.items())[0]
    killed = threading.Event()

    def kill_when_busy():
        # Kill only once chunks are running, so that tasks are lost in flight.
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            processing = client.processing()
            if any(processing.values()):
                os.kill(victim, signal.SIGKILL)
                killed.set()
                return
            time.sleep(0.005)

    killer = threading.Thread(target=kill_when_busy)
    killer.start()
    funnel = monte_carlo(problem, n_trajectories=60_000, seed=10, keep_trajectories=False, client=client,
                         chunk_size=1_000)
    killer.join()
    assert killed.is_set()
    assert_same_run(expected, funnel)
    # The nanny starts a fresh worker in place of the killed one.
    client.wait_for_workers(2, timeout=60)
    assert victim not in client.run(os.getpid).values()


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_a_diverging_trajectory_is_named_in_process_and_on_a_cluster(problem, client):
    # Gains of 1e200 make the turn rate overflow after one step.
    diverging = dataclasses.replace(problem, K=problem.K * 1e200)
    with pytest.raises(FloatingPointError, match="trajectory 0 became non-finite at knot 1"):
        monte_carlo(diverging, n_trajectories=3_000, chunk_size=1_000)
    with pytest.raises(FloatingPointError, match="non-finite at knot 1"):
        monte_carlo(diverging, n_trajectories=3_000, chunk_size=1_000, client=client)
    # The other chunks were cancelled and the client still works.
    assert_same_run(monte_carlo(problem, n_trajectories=1_000, seed=0, keep_trajectories=False),
                    monte_carlo(problem, n_trajectories=1_000, seed=0, keep_trajectories=False, client=client))


def test_the_progress_bar_counts_trajectories_only_when_asked(problem, capsys):
    monte_carlo(problem, n_trajectories=3_000, chunk_size=1_000, progress=True, keep_trajectories=False)
    assert "Monte Carlo" in capsys.readouterr().err
    monte_carlo(problem, n_trajectories=3_000, chunk_size=1_000, keep_trajectories=False)  # under pytest: off
    assert capsys.readouterr().err == ""


def integrator_problem(n_knots=10, dt=0.1):
    """ẋ = w with u = 0 and no feedback: RK4 steps are exact, x_{k+1} − x_k = Δt · w_k."""
    x, u, w = sp.symbols("x u w")
    system = ef.System.from_sympy([x], [u], [w], disturbance=[w], name="integrator")
    reference = ef.Trajectory(dt * np.arange(n_knots), np.zeros((n_knots, 1)), np.zeros((n_knots, 1)))
    return ef.FunnelProblem(system, reference, np.ones((n_knots, 1, 1)), np.zeros((n_knots, 1, 1)),
                            ef.Ellipsoid(np.array([[2.0]])), ef.Ellipsoid(np.array([[2.0 / 0.5**2]])))


@pytest.mark.parametrize("window", [None, 1, 3, 20])
def test_each_trajectory_holds_its_disturbance_over_its_windows(window):
    problem = integrator_problem()
    funnel = monte_carlo(problem, n_trajectories=1_500, seed=4, disturbance_window=window)
    w = np.diff(funnel.trajectories[:, :, 0], axis=0) / 0.1  # (N − 1, S): the w of every interval
    span = problem.n_knots - 1 if window is None else window
    for start in range(0, problem.n_knots - 1, span):
        block = w[start:start + span]
        np.testing.assert_allclose(block, block[:1].repeat(block.shape[0], axis=0), atol=1e-12)
        assert np.all(np.abs(block) <= 0.5 + 1e-12)  # inside W
        if start:  # a new draw: not the previous window's (in one dimension boundary draws are ±0.5)
            inside = np.abs(block[0]) < 0.5 - 1e-9
            assert inside.mean() > 0.4 and np.all(np.abs(block[0] - w[start - 1])[inside] > 1e-12)
    # The first window is the draw of a constant w, whatever the window length.
    constant = monte_carlo(problem, n_trajectories=1_500, seed=4)
    np.testing.assert_array_equal(funnel.trajectories[1], constant.trajectories[1])
    assert ("held over the flight" in funnel.message) == (window is None)


def test_disturbance_window_is_validated():
    with pytest.raises(ValueError, match="disturbance_window"):
        ef.MonteCarloOptions(disturbance_window=0)


@pytest.mark.parametrize("window", [None, 3])
def test_sampled_disturbances_are_those_the_trajectories_felt(window):
    problem = integrator_problem()
    run = monte_carlo(problem, n_trajectories=2_500, seed=6, disturbance_window=window, chunk_size=1_000)
    felt = np.diff(run.trajectories[:, :, 0], axis=0) / 0.1
    np.testing.assert_allclose(ef.funnel.sampled_disturbances(run)[:, :, 0], felt, atol=1e-12)


def test_sampled_disturbances_need_a_monte_carlo_funnel():
    with pytest.raises(ValueError, match="monte_carlo"):
        ef.funnel.sampled_disturbances(ef.linear_ellipsoid(integrator_problem()))


@pytest.mark.parametrize("window, model", [(None, "constant over the flight"), (1, "per step"),
                                           (3, "held over windows of 3 knots"), (50, "constant over the flight")])
def test_a_monte_carlo_funnel_states_its_disturbance_model(window, model):
    run = monte_carlo(integrator_problem(), n_trajectories=100, seed=1, disturbance_window=window,
                      keep_trajectories=False)
    assert run.disturbance_model == model and run.slice_meaning == "estimate"
