"""Sweeps over parameter grids: grid forms, failing points, Dask clusters."""

import os

import numpy as np
import pytest

import edlfunnel as ef
from edlfunnel.sweep import SWEEP_COLUMNS, sweep

distributed = pytest.importorskip("distributed")


def local_cluster():
    # Two worker processes, as on a real cluster (the problem and results are pickled both
    # ways). No dashboard (it needs bokeh), and the scheduler's small HTTP endpoint on a
    # free local port, so that another cluster on this machine holding 8787 is no warning.
    return distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


def dubins_with(wind, n_knots=11):
    if wind < 0:
        raise ValueError(f"wind must be non-negative, got {wind}")
    return ef.scenarios.dubins(n_knots=n_knots, wind=wind)


def initial_deviation(scale):
    return ef.scenarios.dubins(n_knots=11, initial_deviation=(0.1 * scale, 0.1 * scale, 0.1 * scale))


@pytest.fixture(scope="module")
def client():
    with local_cluster() as cluster:
        with distributed.Client(cluster) as client:
            yield client


def test_a_mapping_is_the_cartesian_product_in_order():
    table = sweep(dubins_with, {"wind": [0.0, 0.05], "n_knots": [5, 7, 9]}, method="linear_ellipsoid")
    assert list(table.columns) == ["wind", "n_knots", *SWEEP_COLUMNS]
    assert table[["wind", "n_knots"]].values.tolist() == [[0.0, 5], [0.0, 7], [0.0, 9], [0.05, 5], [0.05, 7],
                                                           [0.05, 9]]
    assert (table["error"] == "").all() and table["success"].all()
    assert (table["guarantee"] == "none").all() and not table["certified"].any()
    assert table["max_remainder_share"].isna().all()  # the linear method bounds no remainder
    assert (table["wall_time"] > 0).all()


def test_numpy_values_are_plain_numbers_in_the_rows_and_messages():
    table = sweep(dubins_with, {"wind": np.array([-0.5, 0.0])}, method="linear_ellipsoid")
    assert table["wind"].tolist() == [-0.5, 0.0] and type(table["wind"][0]) is not np.ndarray
    assert table["error"][0].startswith("grid point (wind=-0.5): make_problem raised ValueError")


def test_a_certified_sweep_matches_the_funnels_it_summarises():
    table = sweep(initial_deviation, [{"scale": 0.5}, {"scale": 1.0}], order=2)
    for scale, row in zip((0.5, 1.0), table.itertuples()):
        funnel = ef.sampling_sos(initial_deviation(scale), order=2)
        assert row.certified and row.success and row.guarantee == "exact step"
        assert row.rho_final == funnel.rho[-1]
        assert row.log_volume_final == funnel.log_volume()[-1]
        assert row.max_remainder_share == np.nanmax(funnel.diagnostics["remainder_share"])
    # A larger initial set gives a larger final slice.
    assert table["log_volume_final"].is_monotonic_increasing


def test_bad_points_give_rows_that_name_them_and_the_others_return():
    # wind=-1 fails in make_problem; wind=0.2 on 11 knots fails to certify (CertificateError).
    table = sweep(dubins_with, {"wind": [-1.0, 0.0, 0.2]}, order=2)
    bad_problem, good, uncertified = table.to_dict("records")
    assert bad_problem["error"] == ("grid point (wind=-1.0): make_problem raised ValueError: "
                                    "wind must be non-negative, got -1.0")
    assert not bad_problem["success"] and np.isnan(bad_problem["rho_final"])
    assert good["error"] == "" and good["certified"]
    assert uncertified["error"].startswith("grid point (wind=0.2): sampling_sos raised CertificateError: step ")
    assert not uncertified["certified"] and np.isnan(uncertified["log_volume_final"])


def test_the_grid_and_the_method_are_checked_before_any_point_runs():
    def never(**point):
        raise AssertionError("make_problem must not be called")

    for grid, message in [({"wind": []}, r"grid\['wind'\] is empty"), ({"wind": 0.1}, r"grid\['wind'\] must be a list"),
                          ({"wind": "0.1"}, r"grid\['wind'\] must be a list"), ([], "no points"),
                          ([{"wind": 0.1}, 0.2], r"grid\[1\] must be a dict"), ({"error": [1]}, "clash"),
                          (3, "grid must be a mapping")]:
        with pytest.raises(ValueError, match=message):
            sweep(never, grid)
    with pytest.raises(ValueError, match="method must be one of"):
        sweep(never, {"wind": [0.1]}, method="bisection")
    with pytest.raises(TypeError, match="unknown option"):
        sweep(never, {"wind": [0.1]}, orderr=2)
    with pytest.raises(TypeError, match="make_problem must be callable"):
        sweep("dubins", {"wind": [0.1]})


def test_monte_carlo_sweeps_are_reproducible():
    table = sweep(dubins_with, {"wind": [0.0, 0.1]}, method="monte_carlo", n_trajectories=500, seed=3,
                  keep_trajectories=False)
    again = sweep(dubins_with, {"wind": [0.0, 0.1]}, method="monte_carlo", n_trajectories=500, seed=3,
                  keep_trajectories=False)
    assert (table["error"] == "").all()
    np.testing.assert_array_equal(table["rho_final"], again["rho_final"])


def test_a_cluster_sweep_gives_the_same_table(client):
    grid = {"wind": [-1.0, 0.0, 0.2], "n_knots": [11]}
    here = sweep(dubins_with, grid, order=2)
    there = sweep(dubins_with, grid, order=2, client=client)
    columns = [c for c in here.columns if c != "wall_time"]
    assert here[columns].equals(there[columns])


@pytest.mark.slow  # ~20 s: two cluster starts and a worker restart
def test_a_point_that_kills_its_worker_becomes_an_error_row():
    # A point that takes its worker down every time: Dask gives up (allowed-failures) and
    # the sweep reports it, while the other points still return.
    def crash(wind):
        if wind == 0.3:
            os._exit(1)
        return dubins_with(wind, n_knots=5)

    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with local_cluster() as cluster, distributed.Client(cluster) as client:
            table = sweep(crash, {"wind": [0.0, 0.3, 0.1]}, method="linear_ellipsoid", client=client)
            client.wait_for_workers(2, timeout=60)  # closing during the nanny's restart waits for its timeout
    assert list(table["error"] == "") == [True, False, True]
    assert table["error"][1].startswith("grid point (wind=0.3): the Dask task raised KilledWorker")


def test_the_sweep_shows_one_bar_over_the_points_and_none_of_the_solver(capsys):
    sweep(initial_deviation, {"scale": [0.5]}, order=2, progress=True)
    shown = capsys.readouterr().err
    assert "sweep (sampling_sos)" in shown and "sampling SOS" not in shown
    sweep(initial_deviation, {"scale": [0.5]}, order=2)  # under pytest: no bar
    assert capsys.readouterr().err == ""
