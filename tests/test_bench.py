"""Tests of edlfunnel.bench on tiny inputs: table shapes and finite numbers, no timing assertions."""

import numpy as np
import pytest

from edlfunnel import bench
from edlfunnel.scenarios import dubins


@pytest.fixture(scope="module")
def dubins_run():
    return bench.benchmark_problem("dubins", dubins(n_knots=11), n_monte_carlo=50, seed=0)


def test_method_rows_have_the_columns_and_finite_numbers(dubins_run):
    table, funnels = dubins_run
    assert list(table.columns) == bench.METHOD_COLUMNS
    assert len(table) == len(bench.METHODS)
    assert np.all(np.isfinite(table[["wall_s", "per_knot_ms", "rho_final"]].to_numpy(float)))
    sos = table[table["method"].str.contains("SOS")]
    assert sos["certified"].all()
    assert np.all(np.isfinite(sos[["solver_s", "solver_share", "rho_rel_diff", "rho_over_mc"]].to_numpy(float)))
    assert {"sampling_sos", "multiplier_sos", "monte_carlo", "reference"} <= set(funnels)


def test_sos_levels_agree_with_the_reference(dubins_run):
    table, _ = dubins_run
    sos = table[table["method"].str.contains("SOS")]
    assert (sos["rho_rel_diff"] < 1e-3).all()
    # Every certified level contains the Monte Carlo envelope.
    assert (sos["rho_over_mc"] >= 1.0).all()


def test_too_large_multiplier_is_recorded_not_raised():
    table, funnels = bench.benchmark_problem("dubins", dubins(n_knots=3), methods=("multiplier_sos",),
                                             multiplier_max_gram=5)
    assert table["note"].iloc[0] == "too large: Gram 10"
    assert "multiplier_sos" not in funnels


def test_per_knot_table(dubins_run):
    _, funnels = dubins_run
    frame = bench.per_knot_table({"dubins": funnels})
    assert list(frame.columns) == ["problem", "method", "step", "gram_size", "rows", "solve_ms"]
    assert len(frame) == 3 * 10  # three SOS methods, ten steps each
    assert np.all(np.isfinite(frame["solve_ms"]))


def test_scaling_table_columns_and_sizes():
    frame = bench.scaling_table(dims=(2, 3), n_knots=3)
    assert list(frame.columns) == bench.SCALING_COLUMNS
    assert len(frame) == 2 * 3
    assert np.all(np.isfinite(frame[["per_knot_ms", "solve_ms", "rho_final", "rho_rel_diff"]].to_numpy(float)))
    multiplier = frame[frame["method"].str.startswith("multiplier")]
    assert list(multiplier["gram_size"]) == [6, 10]  # C(n + 2, 2)


def test_targets_table_reports_a_verdict(dubins_run):
    table, _ = dubins_run
    targets = bench.targets_table(table)
    assert list(targets.columns) == ["target", "threshold", "measured", "verdict"]
    assert set(targets["verdict"]) <= {"MET", "NOT MET", "~60 s"}


def test_slice_problem_rejects_bad_sizes():
    with pytest.raises(ValueError, match="n_knots"):
        bench.slice_problem(dubins(n_knots=5), 6)


def test_main_writes_the_csvs(tmp_path, monkeypatch):
    # A stand-in for the heavy method table keeps this a test of main's plumbing.
    table, funnels = bench.benchmark_problem("dubins", dubins(n_knots=3), n_monte_carlo=20)
    monkeypatch.setattr(bench, "method_table", lambda quick, seed: (table, {"dubins": funnels}))
    tables = bench.main(["--quick", "--no-scaling", "--out", str(tmp_path / "results.csv")])
    assert (tmp_path / "results.csv").exists() and (tmp_path / "per_knot.csv").exists()
    assert set(tables) == {"methods", "per_knot", "targets"}
