"""Tests of the benchmark suite (``benchmarks/``) on tiny inputs, against truth the suite does not produce.

Every funnel figure of a row is checked against an independent solve of the same problem
through the library's own API (never against the funnel the suite returned); a timing cell
is checked for being a positive finite number that fits inside the wall clock of the call.
The repository root, which holds ``benchmarks``, is on ``sys.path`` through pytest's
``pythonpath`` setting in pyproject.toml.
"""

import dataclasses
import datetime
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import edlfunnel as ef
from benchmarks import common, methods, per_knot, shapes, targets, threads, verify
from benchmarks.cli import SECTIONS, main
from benchmarks.monte_carlo import MONTE_CARLO_COLUMNS, monte_carlo_table
from benchmarks.scaling import SCALING_COLUMNS, scaling_table
from edlfunnel.funnel import contact, radius_ratio
from edlfunnel.scenarios import chain

ROOT = Path(__file__).resolve().parent.parent

#: The method labels of the tables, as a reader of the CSV sees them.
LABELS = ["sampling SOS (ipm)", "sampling SOS (Clarabel, generic)", "multiplier SOS (Clarabel)", "Monte Carlo",
          "linear ellipsoid"]


def _positive_finite(values):
    values = np.asarray(values, dtype=float)
    return bool(values.size and np.all(np.isfinite(values)) and np.all(values > 0))


@pytest.fixture(scope="module")
def dubins_methods():
    problem = ef.scenarios.dubins().segment(0, 6)
    start = time.perf_counter()
    table, _ = methods.benchmark_problem("dubins", problem, n_monte_carlo=200, seed=0)
    return problem, table, time.perf_counter() - start


def test_method_timing_cells_are_positive_and_fit_in_the_call(dubins_methods):
    _, table, elapsed = dubins_methods
    assert list(table.columns) == methods.METHOD_COLUMNS
    assert list(table["method"]) == LABELS
    assert _positive_finite(table["wall_s"]) and _positive_finite(table["per_knot_ms"])
    # Each solve is timed inside the call, after its own warm-up.
    assert table["wall_s"].sum() < elapsed
    solver_share = table["solver_share"].dropna()
    assert len(solver_share) == 3 and ((solver_share > 0) & (solver_share <= 1)).all()


def test_method_funnel_columns_agree_with_independent_solves(dubins_methods):
    problem, table, _ = dubins_methods
    envelope = ef.monte_carlo(problem, n_trajectories=200, seed=0, keep_trajectories=False)
    fresh = dict(zip(LABELS, (ef.compute_funnel(problem, "sampling_sos", seed=0),
                              ef.compute_funnel(problem, "sampling_sos", seed=0, solver="CLARABEL"),
                              ef.compute_funnel(problem, "multiplier_sos"), envelope,
                              ef.compute_funnel(problem, "linear_ellipsoid"))))
    for row in table.itertuples():
        funnel = fresh[row.method]
        assert row.knots == problem.n_knots and pd.isna(row.failed_knot)
        assert row.rho_final == funnel.rho[-1]
        assert row.rho_over_mc == pytest.approx(funnel.rho[-1] / envelope.rho[-1], rel=1e-12)
        assert row.certified == funnel.certified and row.guarantee == funnel.guarantee
        for column in ("gram_size", "rows"):
            largest = funnel.diagnostics[column].max()  # NaN for methods without an SDP
            assert (pd.isna(getattr(row, column)) and pd.isna(largest)) or getattr(row, column) == largest
    notes = table.set_index("method")["note"]
    assert notes["sampling SOS (ipm)"] == f"order {fresh['sampling SOS (ipm)'].options.order}"
    assert notes["multiplier SOS (Clarabel)"] == f"order {fresh['multiplier SOS (Clarabel)'].options.order}"
    assert notes["Monte Carlo"] == "200 trajectories"
    # Certified levels contain the Monte Carlo envelope.
    assert (table.loc[table["certified"], "rho_over_mc"] >= 1.0).all()


def test_the_bench_methods_are_the_librarys():
    assert {method for method, _ in common.BENCH_METHODS.values()} == set(ef.funnel.METHODS)
    assert set(common.BENCH_METHODS) == set(common.LABELS)


def test_failed_solve_is_recorded_with_its_knot_and_the_other_rows_remain():
    # Twenty times the bench's wind: the slices outgrow their Taylor model at step 8.
    problem = ef.scenarios.dubins(wind=20 * common.WIND).segment(0, 13)
    with pytest.raises(ef.CertificateError) as failure:
        ef.sampling_sos(problem, seed=0, progress=False)
    keys = ("sampling_sos", "monte_carlo", "linear_ellipsoid")
    table, funnels = methods.benchmark_problem("dubins_wind", problem, methods=keys, n_monte_carlo=50)
    failed = table.iloc[0]
    assert failure.value.knot > 0  # a knot of its own, not a default
    assert failed["failed_knot"] == failure.value.knot
    assert not failed["certified"] and np.isnan(failed["rho_final"]) and pd.isna(failed["guarantee"])
    assert _positive_finite([failed["wall_s"]])  # timed up to the failure
    assert "sampling_sos" not in funnels
    assert list(table["method"]) == ["sampling SOS (ipm)", "Monte Carlo", "linear ellipsoid"]
    assert table.iloc[1:]["rho_final"].notna().all() and table.iloc[1:]["failed_knot"].isna().all()


def test_options_reach_the_solver_and_a_forced_failure_names_knot_zero():
    problem = ef.scenarios.dubins().segment(0, 4)
    tiny = 1e-6  # far below rho_1: the first step exceeds it
    with pytest.raises(ValueError, match="methods must be among"):
        methods.benchmark_problem("dubins", problem, methods=("sampling_sos", "simplex"))
    table, _ = methods.benchmark_problem("dubins", problem, methods=("sampling_sos",),
                                         options={"sampling_sos": {"max_level": tiny}})
    assert table["failed_knot"].iloc[0] == 0


def test_shapes_rows_agree_with_an_independent_tightness():
    problem = ef.scenarios.dubins().segment(0, 6)
    table, _ = shapes.shapes_rows("dubins", problem, n_monte_carlo=200, seed=0)
    assert list(table.columns) == shapes.SHAPES_COLUMNS
    assert list(table["shapes"]) == ["fixed", "optimized"]
    trajectories = ef.monte_carlo(problem, n_trajectories=200, seed=0, keep_trajectories=True).trajectories
    every = shapes.radius_every(problem.n_knots)
    for row in table.itertuples():
        funnel = ef.sampling_sos(problem, shapes=row.shapes, seed=0)
        assert row.order == funnel.options.order and row.certified == funnel.certified
        touching = contact(funnel, trajectories)[1:]  # knot 0 is the initial set itself
        assert row.contact_min == touching.min() and row.contact_last == touching[-1]
        # The same funnel and states translated to the reference (the ratio does not change).
        at_origin = dataclasses.replace(funnel, reference=ef.Trajectory(funnel.t, np.zeros_like(funnel.reference.x),
                                                                        funnel.reference.u),
                                        certified=False, guarantee="none")
        deviations = trajectories - funnel.reference.x[:, None, :]
        assert row.radius_ratio_max == np.nanmax(radius_ratio(at_origin, deviations, every=every)[1:])
        assert row.radius_ratio_max == pytest.approx(np.nanmax(radius_ratio(funnel, trajectories, every=every)[1:]),
                                                     rel=1e-3)
        assert row.radius_knots == f"0:{problem.n_knots - 1}:{every}"
        assert row.log_volume_last == funnel.log_volume()[-1]
        assert row.condition_max == funnel.diagnostics["condition"].max()
        assert _positive_finite([row.wall_s, row.solver_ms_per_step])
        assert row.n_monte_carlo == 200


def test_shapes_failure_keeps_the_other_shape():
    base = ef.scenarios.dubins().segment(0, 6)
    # 10x the initial semi-axes: the fixed shapes' first step leaves the Taylor model's region.
    problem = dataclasses.replace(base, initial_set=ef.Ellipsoid(base.initial_set.matrix * 1e-2))
    with pytest.raises(ef.CertificateError) as failure:
        ef.sampling_sos(problem, seed=0, progress=False)
    table, funnels = shapes.shapes_rows("dubins", problem, n_monte_carlo=100, seed=0)
    fixed, optimized = table.iloc[0], table.iloc[1]
    assert fixed["failed_knot"] == failure.value.knot
    assert not fixed["certified"] and np.isnan(fixed["contact_min"])
    assert "fixed" not in funnels
    fresh = ef.sampling_sos(problem, shapes="optimized", seed=0)
    assert optimized["certified"] == fresh.certified and pd.isna(optimized["failed_knot"])


def test_radius_every_divides_the_steps_with_few_knots():
    for n_knots in range(2, 130):
        every = shapes.radius_every(n_knots)
        steps = n_knots - 1
        assert steps % every == 0 and steps // every <= shapes.RADIUS_KNOTS
        assert all(steps % e or steps // e > shapes.RADIUS_KNOTS for e in range(1, every))


def test_threads_table_two_processes_identical_levels():
    table = threads.threads_table("dubins", n_knots=3, order=3, seed=0, timeout=300)
    assert list(table.columns) == threads.THREADS_COLUMNS
    assert list(table["OPENBLAS_NUM_THREADS"]) == ["1", "unset", "unset"]
    assert table["workers"].iloc[-1] == 1  # the serial run, which the others are compared with
    assert table["levels_identical"].all() and (table["rho_max_rel_diff"] == 0).all()
    assert (table["taylor_models_per_knot"] >= 1).all()
    assert (table["knots"] == 3).all() and table["certified"].all()
    fresh = ef.sampling_sos(ef.scenarios.dubins().segment(0, 3), order=3, seed=0, progress=False)
    assert (table["rho_final"] == fresh.rho[-1]).all()
    assert _positive_finite(table["wall_s"]) and _positive_finite(table["solver_s"])
    assert (table["process_s"] > table["wall_s"]).all()  # the child also imports and warms up
    assert (table["solver_s"] < table["wall_s"]).all()


def _peer_csv(path, rows):
    base = dict(implementation="pydrake multiplier SOS, no check (level = beta)", problem="dubins", knots=61,
                rounding_check=False, per_knot_ms=7.25, sdp_ms=None, date="2027-01-02", machine="a test box, 2 cores",
                drake="9.9.9", source="written by the test")
    pd.DataFrame([dict(base, **row) for row in rows], columns=per_knot.PYDRAKE_COLUMNS).to_csv(path, index=False)
    return path


def test_the_committed_pydrake_figures_are_read_with_their_date():
    figure = per_knot.read_pydrake_reference()
    assert per_knot.PYDRAKE_CSV == ROOT / "benchmarks" / "results" / "pydrake_reference.csv"
    assert figure.per_knot_ms == 9.8 and figure.date == datetime.date(2026, 12, 16)
    assert figure.drake == "1.51.1" and "pydrake_reference.py" in figure.source


def test_the_pydrake_csv_gives_the_row_without_rounding_check(tmp_path):
    path = _peer_csv(tmp_path / "peer.csv", [dict(rounding_check=True, per_knot_ms=11.5), {}])
    figure = per_knot.read_pydrake_reference(path)
    assert figure.per_knot_ms == 7.25 and figure.date == datetime.date(2027, 1, 2)
    assert figure.machine == "a test box, 2 cores" and figure.drake == "9.9.9"
    pd.read_csv(path).drop(columns="date").to_csv(tmp_path / "no_date.csv", index=False)
    with pytest.raises(ValueError, match="date"):
        per_knot.read_pydrake_reference(tmp_path / "no_date.csv")
    with pytest.raises(ValueError, match="'entry'"):
        per_knot.read_pydrake_reference(path, problem="entry")
    assert per_knot.read_pydrake_reference(tmp_path / "absent.csv") is None


@pytest.fixture(scope="module")
def dubins_run():
    return common.timed_solve("sampling_sos", ef.scenarios.dubins().segment(0, 6), seed=0, progress=False)


def test_per_knot_timing_cells_and_the_peer_figure_with_its_date(dubins_run, tmp_path):
    table = per_knot.per_knot_table(dubins_run, _peer_csv(tmp_path / "peer.csv", [{}]))
    assert list(table.columns) == per_knot.PER_KNOT_COLUMNS
    ours, peer = table.iloc[0], table.iloc[1]
    assert _positive_finite([ours[c] for c in ("per_knot_ms", "sdp_ms", "rest_ms", "sdp_median_ms")])
    assert 0 < ours["sdp_share"] < 1
    assert ours["sdp_ms"] + ours["rest_ms"] <= ours["per_knot_ms"] * (1 + 1e-9)
    assert ours["source"] == "measured" and ours["measured_on"] == datetime.date.today().isoformat()
    assert peer["per_knot_ms"] == 7.25 and peer["measured_on"] == "2027-01-02"
    assert peer["source"] == "written by the test; drake 9.9.9, a test box, 2 cores"
    goal = targets.targets_table({"per_knot": table}).set_index("target").loc["Dubins fixed funnel per knot (ms)"]
    assert "2027-01-02" in goal["threshold"]
    assert goal["verdict"] == ("MET" if ours["per_knot_ms"] <= 7.25 else "NOT MET")
    with pytest.raises(ValueError, match="knot 2"):
        per_knot.per_knot_table(common.Run(None, 1.0, 6, failed_knot=2))


def test_a_missing_pydrake_csv_gives_a_not_measured_cell(dubins_run, tmp_path):
    table = per_knot.per_knot_table(dubins_run, tmp_path / "absent.csv")
    peer = table.iloc[1]
    assert np.isnan(peer["per_knot_ms"]) and pd.isna(peer["measured_on"])
    assert peer["source"].startswith("not measured") and "absent.csv" in peer["source"]
    goal = targets.targets_table({"per_knot": table}).set_index("target").loc["Dubins fixed funnel per knot (ms)"]
    assert goal["verdict"] == "NOT MEASURED" and "not measured" in goal["source"]


def test_monte_carlo_table_cluster_equals_in_process():
    table, _ = monte_carlo_table("dubins", n_trajectories=3000, n_workers=2, seed=0, n_knots=4)
    assert list(table.columns) == MONTE_CARLO_COLUMNS
    assert _positive_finite(table["wall_s"]) and _positive_finite(table["ratio"])
    assert table["startup_s"].iloc[1] > 0
    assert table["identical"].iloc[1]


def test_scaling_rows_match_fresh_solves():
    table = scaling_table(dims=(2,), n_knots=3)
    assert list(table.columns) == SCALING_COLUMNS
    assert len(table) == 3 and _positive_finite(table["per_knot_ms"]) and _positive_finite(table["solve_ms"])
    problem = chain(2, n_knots=3)
    by_method = table.set_index("method")
    fresh = ef.sampling_sos(problem, order=3, seed=0, progress=False)
    assert by_method.loc["sampling SOS (ipm)", "rho_final"] == fresh.rho[-1]
    multiplier = ef.multiplier_sos(problem, order=3)
    assert by_method.loc["multiplier SOS (Clarabel)", "gram_size"] == multiplier.diagnostics["gram_size"].max()
    assert by_method.loc["multiplier SOS (Clarabel)", "rho_final"] == multiplier.rho[-1]
    assert (table["rho_rel_diff"] < 1e-3).all()


def _verdicts(tables):
    return targets.targets_table(tables).set_index("target")["verdict"].to_dict()


def test_targets_wrong_side_is_not_met():
    threads_rows = pd.DataFrame([
        dict(problem="entry", knots=121, OPENBLAS_NUM_THREADS="1", wall_s=12.0, certified=True, failed_knot=pd.NA),
        dict(problem="entry", knots=121, OPENBLAS_NUM_THREADS="unset", wall_s=8.0, certified=True, failed_knot=pd.NA),
    ])
    per_knot_rows = pd.DataFrame([dict(per_knot_ms=2.5, knots=61, source="measured", measured_on="2027-01-03"),
                                  dict(per_knot_ms=3.0, knots=61, source="quoted", measured_on="2027-01-02")])
    mc = pd.DataFrame([dict(where="in-process", n_trajectories=10**6, ratio=1.0, identical=True),
                       dict(where="LocalCluster, 2 workers", n_trajectories=10**6, ratio=0.5, identical=False)])
    shapes_rows = pd.DataFrame([
        dict(problem="dubins", shapes="optimized", knots=61, certified=True, failed_knot=pd.NA, wall_s=5.0,
             contact_min=0.4, radius_ratio_max=1.5, n_monte_carlo=10_000),
        dict(problem="msl_entry", shapes="optimized", knots=121, certified=False, failed_knot=53, wall_s=20.0,
             contact_min=np.nan, radius_ratio_max=np.nan, n_monte_carlo=10_000),
        dict(problem="msl_family", shapes="optimized", knots=121, certified=False, failed_knot=53, wall_s=20.0,
             contact_min=np.nan, radius_ratio_max=np.nan, n_monte_carlo=10_000),
    ])
    family = f"shape-optimised MSL-size dispersions, ±{100 * ef.scenarios.MSL_CERTIFIED_DENSITY:g} % density"
    tables = dict(threads=threads_rows, per_knot=per_knot_rows, monte_carlo=mc, shapes=shapes_rows)
    assert _verdicts(tables) == {
        "entry fixed funnel, no slower than before the exact-remainder change (s)": "MET",
        "entry fixed funnel, OPENBLAS_NUM_THREADS=1 (s)": "NOT MET",
        "entry fixed funnel, OPENBLAS_NUM_THREADS=unset (s)": "MET",
        "Dubins fixed funnel per knot (ms)": "MET",
        "Monte Carlo 10^6 entry, cluster / in-process wall": "NOT MET",  # fast but not identical
        "shape-optimised Dubins: certified": "MET",
        "shape-optimised Dubins: min contact over the knots": "NOT MET",
        "shape-optimised Dubins: max radius ratio over the knots": "MET",
        "shape-optimised MSL-size entry (±20 % density): certified": "NOT MET",
        f"{family}: certified": "NOT MET",
        f"{family}: wall (s)": "NOT MET",  # fast, but it failed
        "... its min contact over the knots (own disturbance model)": "NOT MET",
        "... its max radius ratio (own disturbance model)": "NOT MET",
        "verify / solve wall, default funnels": "NOT MEASURED",
        "entry fixed funnel with a worker: levels bit-identical to the serial run": "NOT MEASURED",
        "entry fixed funnel: Taylor-model evaluations per knot": "NOT MEASURED",
        "structured IPM: time per iteration / its LAPACK kernels": "NOT MEASURED",
        "entry_bounds on the book's entry funnel (s)": "NOT MEASURED",
        "sweep: a failing point / a certifying one (wall)": "NOT MEASURED",
    }
    # The same figures on the right side of every target.
    threads_rows.loc[0, "wall_s"] = 9.0
    per_knot_rows.loc[0, "per_knot_ms"] = 3.5
    mc.loc[1, "identical"] = True
    shapes_rows.loc[0, "contact_min"] = 0.6
    shapes_rows.loc[1, ["certified", "failed_knot"]] = [True, pd.NA]
    shapes_rows.loc[2, ["certified", "failed_knot", "contact_min", "radius_ratio_max"]] = [True, pd.NA, 0.6, 1.7]
    verdicts = _verdicts(tables)
    assert verdicts["entry fixed funnel, OPENBLAS_NUM_THREADS=1 (s)"] == "MET"
    assert verdicts["Dubins fixed funnel per knot (ms)"] == "NOT MET"
    assert verdicts["Monte Carlo 10^6 entry, cluster / in-process wall"] == "MET"
    assert verdicts["shape-optimised Dubins: min contact over the knots"] == "MET"
    assert verdicts["shape-optimised MSL-size entry (±20 % density): certified"] == "MET"
    assert all(verdicts[name] == "MET" for name in (f"{family}: certified", f"{family}: wall (s)",
                                                    "... its min contact over the knots (own disturbance model)",
                                                    "... its max radius ratio (own disturbance model)"))


def test_targets_without_measurements_are_not_measured():
    table = targets.targets_table({})
    assert list(table.columns) == targets.TARGET_COLUMNS
    assert set(table["verdict"]) == {"NOT MEASURED"}


def test_the_goals_are_stated_with_unit_and_meaning_and_decide_the_verdicts(monkeypatch):
    for name, goal in targets.GOALS.items():
        assert math.isfinite(goal.value) and goal.value > 0, name
        assert goal.unit and len(goal.meaning) > 20, name
        assert "issue" not in goal.meaning
    ipm = pd.DataFrame([dict(problem="entry", sdps=30, rows=450, iterations_per_sdp=12.6, ratio=1.2)])
    target = "structured IPM: time per iteration / its LAPACK kernels"
    assert _verdicts({"ipm": ipm})[target] == "MET"
    monkeypatch.setitem(targets.GOALS, "ipm_overhead", targets.Goal(1.1, "1", "a stricter goal for this test"))
    assert _verdicts({"ipm": ipm})[target] == "NOT MET"
    assert targets.targets_table({"ipm": ipm}).set_index("target").loc[target, "threshold"] == "<= 1.1"


def test_main_writes_what_it_returns(tmp_path):
    tables = main(["--only", "targets", "--out", str(tmp_path)])
    assert set(tables) == {"targets"}
    written = pd.read_csv(tmp_path / "targets.csv")
    assert list(written["target"]) == list(tables["targets"]["target"])
    assert (tmp_path / "environment.csv").exists()


def test_only_rejects_an_unknown_section_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--only", "shapes,nonsense", "--out", str(tmp_path)])
    assert stop.value.code == 2
    message = capsys.readouterr().err
    assert "unknown section(s) nonsense" in message and all(section in message for section in SECTIONS)
    assert not any(tmp_path.iterdir())  # nothing ran


def test_python_m_benchmarks_runs_from_the_repository_root(tmp_path):
    done = subprocess.run([sys.executable, "-m", "benchmarks", "--only", "nonsense", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2 and "unknown section(s) nonsense" in done.stderr
    assert "python -m benchmarks" in done.stderr  # the usage line names the command


def test_scenario_rejects_bad_arguments():
    with pytest.raises(ValueError, match="stop"):
        common.scenario("dubins", 62)
    with pytest.raises(ValueError, match="name"):
        common.scenario("mars")


def test_verify_table_times_verify_against_the_solve_and_says_what_each_funnel_claims():
    cases = {"fixed shapes": ("dubins", {}), "optimised shapes": ("dubins", {"shapes": "optimized", "wrap_steps": 4})}
    table = verify.verify_table(cases, n_knots=11)
    assert list(table.columns) == verify.VERIFY_TABLE_COLUMNS and list(table["case"]) == list(cases)
    assert table["success"].all() and table["certified"].all()
    assert _positive_finite(table["solve_s"]) and _positive_finite(table["verify_s"])
    problem = ef.scenarios.dubins().segment(0, 11)
    for row, (_, options) in zip(table.itertuples(), cases.values()):
        assert row.rho_final == ef.sampling_sos(problem, seed=0, **options).rho[-1]
    assert list(table["slice_meaning"]) == ["one-step invariant", "trajectories from S1"]
    assert list(table["disturbance_model"]) == ["none", "none"]
    verdicts = _verdicts({"verify": table})
    assert verdicts["verify / solve wall, default funnels"] == ("MET" if (table["ratio"] <= 2).all() else "NOT MET")


def test_speed_targets_on_both_sides():
    threads_rows = pd.DataFrame([
        dict(problem="entry", knots=121, OPENBLAS_NUM_THREADS="unset", workers=2, wall_s=8.0, certified=True,
             failed_knot=pd.NA, levels_identical=True, taylor_models_per_knot=1.05),
        dict(problem="entry", knots=121, OPENBLAS_NUM_THREADS="unset", workers=1, wall_s=13.0, certified=True,
             failed_knot=pd.NA, levels_identical=True, taylor_models_per_knot=1.05),
    ])
    ipm = pd.DataFrame([dict(problem="entry", sdps=30, rows=450, iterations_per_sdp=12.6, ratio=1.2)])
    waits = pd.DataFrame([dict(entry_bounds_s=9.0, failing_point_ratio=0.5, note="")])
    names = ("entry fixed funnel with a worker: levels bit-identical to the serial run",
             "entry fixed funnel: Taylor-model evaluations per knot",
             "structured IPM: time per iteration / its LAPACK kernels",
             "entry_bounds on the book's entry funnel (s)", "sweep: a failing point / a certifying one (wall)")
    verdicts = _verdicts(dict(threads=threads_rows, ipm=ipm, waits=waits))
    assert all(verdicts[name] == "MET" for name in names)
    threads_rows.loc[0, ["levels_identical", "taylor_models_per_knot"]] = [False, 1.3]
    ipm.loc[0, "ratio"], waits.loc[0, ["entry_bounds_s", "failing_point_ratio"]] = 1.5, [12.0, 4.0]
    verdicts = _verdicts(dict(threads=threads_rows, ipm=ipm, waits=waits))
    assert all(verdicts[name] == "NOT MET" for name in names)
