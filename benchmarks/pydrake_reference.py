"""An independent pydrake multiplier-SOS funnel on the bench's Dubins problem, timed side by
side with ``edlfunnel.sampling_sos`` and ``edlfunnel.multiplier_sos`` in one process.

drake is not a dependency of edlfunnel (it is large, and the library does not need it):
this script measures the peer figure of the bench's ``per_knot`` section and writes it, with
the date of its run and the machine, to ``benchmarks/results/pydrake_reference.csv``
(:data:`benchmarks.per_knot.PYDRAKE_CSV`, columns :data:`benchmarks.per_knot.PYDRAKE_COLUMNS`),
which the bench reads. Run it in a separate environment, from the repository root::

    python3.11 -m venv /tmp/drake-venv
    /tmp/drake-venv/bin/pip install drake -r requirements.txt
    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src /tmp/drake-venv/bin/python -m benchmarks.pydrake_reference

Per knot k (the program of ``edlfunnel.multiplier_sos``; Dubins: n = 3, p = 0):

    min β  s.t.  β − ĝ_k(z) − λ(z)(zᵀz − 1) is SOS in the full Gram basis of monomials of
                 degree ≤ t = 2, λ free of degree 2t − 2,

with ĝ_k's coefficients from edlfunnel itself (the same stage objects, so both programs
certify the same polynomial); then, like edlfunnel, level = β + margin (the residual's
ℓ1 norm plus the negative part of λ_min(Q) times min(G, t + 1)) and ρ_{k+1} = level · ρ_k.
A funnel without the rounding check (ρ_{k+1} = β ρ_k) is timed too.
"""

import datetime
import importlib.metadata
import sys
import time

import numpy as np
import pandas as pd
from pydrake.all import MathematicalProgram, Monomial, MonomialBasis, Polynomial, Solve, Variables

from edlfunnel.funnel.multiplier_sos import _stage_coefficients
from edlfunnel.funnel.options import MultiplierSOSOptions
from edlfunnel.funnel.stage import build_stages
from edlfunnel.polynomials import monomial_exponents

from benchmarks.common import machine, scenario, timed_solve
from benchmarks.per_knot import PYDRAKE_COLUMNS, PYDRAKE_CSV

ORDER = MultiplierSOSOptions().order  # 3, edlfunnel's default
TOL = MultiplierSOSOptions().tol
REPEATS = 3


def drake_knot(g_coefficients, exponents, n, t, check=True):
    """Build and solve one knot's SOS program. Returns dict with beta, margin, times, solver."""
    t0 = time.perf_counter()
    prog = MathematicalProgram()
    z = prog.NewIndeterminates(n, "z")
    zvars = Variables(z)
    beta = prog.NewContinuousVariables(1, "beta")[0]
    lam = prog.NewFreePolynomial(zvars, 2 * t - 2, "l")
    g = Polynomial({Monomial(z, alpha): float(c) for alpha, c in zip(exponents, g_coefficients) if c != 0.0})
    sphere = Polynomial(z @ z - 1.0)
    p = Polynomial({Monomial(): beta + 0.0}) - g - lam * sphere  # beta: a decision variable, not an indeterminate
    basis = MonomialBasis(zvars, t)  # all 10 monomials of degree <= t (no Newton-polytope pruning)
    Q = prog.AddSosConstraint(p, basis)
    prog.AddLinearCost(beta)
    t1 = time.perf_counter()
    result = Solve(prog)
    t2 = time.perf_counter()
    ok_solver = result.is_success()
    beta_v = float(result.GetSolution(beta))
    if not check:  # a plain pydrake funnel: take beta as the level, no rounding check
        return dict(beta=beta_v, residual=0.0, margin=0.0, ok=ok_solver, status=str(result.get_solution_result()),
                    solver=result.get_solver_id().name(), build_s=t1 - t0, solve_s=t2 - t1, check_s=0.0,
                    gram=len(Q))
    Qv = result.GetSolution(Q)
    Qv = 0.5 * (Qv + Qv.T)
    # Residual e = beta - g - lam (z'z - 1) - m'Qm, coefficient-wise (like edlfunnel's check).
    lhs = result.GetSolution(p)
    mQm = Polynomial()
    for i in range(len(basis)):
        for j in range(len(basis)):
            mQm += Polynomial({basis[i] * basis[j]: float(Qv[i, j])})
    e = lhs - mQm
    residual = float(sum(abs(c.Evaluate()) for c in e.monomial_to_coefficient_map().values()))
    G = len(basis)
    margin = max(0.0, -float(np.linalg.eigvalsh(Qv)[0])) * min(G, t + 1) + residual
    t3 = time.perf_counter()
    return dict(beta=beta_v, residual=residual, margin=margin, ok=ok_solver and residual <= TOL * max(1, abs(beta_v)),
                status=str(result.get_solution_result()), solver=result.get_solver_id().name(),
                build_s=t1 - t0, solve_s=t2 - t1, check_s=t3 - t2, gram=G)


def drake_funnel(problem, check=True):
    """The forward funnel, knot by knot. Returns rho, rho_raw, per-knot records, total wall (s)."""
    start = time.perf_counter()
    n, N = problem.system.n, problem.n_knots
    assert problem.system.p == 0
    t = MultiplierSOSOptions(order=ORDER).multiplier_degree_used // 2 + 1
    exponents = monomial_exponents(n, 2 * t)
    stages = build_stages(problem, "paper", ORDER)  # the same stage objects multiplier_sos uses
    stage_s = time.perf_counter() - start
    rho = np.empty(N)
    rho[0] = problem.initial_rho()
    beta_raw = np.empty(N - 1)
    records = []
    for k in range(N - 1):
        k0 = time.perf_counter()
        g = _stage_coefficients(stages[k], rho[k], exponents)
        kg = time.perf_counter()
        r = drake_knot(g, exponents, n, t, check)
        r["coeff_s"] = kg - k0
        r["knot_s"] = time.perf_counter() - k0
        if not r["ok"]:
            print(f"  knot {k}: not verified: {r['status']} residual {r['residual']:.3g}", file=sys.stderr)
        rho[k + 1] = (r["beta"] + (r["margin"] if r["ok"] else 0.0)) * rho[k]
        beta_raw[k] = r["beta"]
        records.append(r)
    wall = time.perf_counter() - start
    return rho, beta_raw, records, wall, stage_s


def max_rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def main():
    problem = scenario("dubins")  # the bench's per_knot problem: dubins(), 61 knots
    N = problem.n_knots
    steps = N - 1
    print(f"drake {importlib.metadata.version('drake')}; "
          f"python {sys.version.split()[0]}; numpy {np.__version__}; OPENBLAS_NUM_THREADS=1")
    print(f"problem: benchmarks.scenario('dubins') = dubins(): n_knots={N}, n={problem.system.n}, "
          f"p={problem.system.p}; pydrake / multiplier_sos: stage='paper', order={ORDER}")

    # ---- pydrake: one warm-up run, then REPEATS timed runs ----
    drake_funnel(problem)
    dr_runs = [drake_funnel(problem) for _ in range(REPEATS)]
    walls = [r[3] for r in dr_runs]
    i_med = int(np.argsort(walls)[len(walls) // 2])
    rho_d, beta_raw, recs, wall_d, stage_d = dr_runs[i_med]
    solvers = sorted({r["solver"] for r in recs})
    rho_raw = rho_d[0] * np.concatenate([[1.0], np.cumprod(beta_raw)])
    sdp = np.array([r["build_s"] + r["solve_s"] for r in recs]) * 1e3
    solve_only = np.array([r["solve_s"] for r in recs]) * 1e3
    build_only = np.array([r["build_s"] for r in recs]) * 1e3
    knot = np.array([r["knot_s"] for r in recs]) * 1e3
    print(f"pydrake solver: {solvers}; Gram size {recs[0]['gram']}; all knots verified: {all(r['ok'] for r in recs)}; "
          f"max residual {max(r['residual'] for r in recs):.2e}; statuses {sorted({r['status'] for r in recs})}")
    print(f"pydrake per knot (ms, median run of {REPEATS}):")
    print(f"  (a) build+Solve: median {np.median(sdp):.3f}  mean {sdp.mean():.3f}   "
          f"[build median {np.median(build_only):.3f}, Solve median {np.median(solve_only):.3f} mean {solve_only.mean():.3f}]")
    print(f"  (b) whole knot (g coeffs + build + Solve + residual check): median {np.median(knot):.3f}  mean {knot.mean():.3f}")
    print(f"  parts: g coeffs (edlfunnel _stage_coefficients) median {1e3 * np.median([r['coeff_s'] for r in recs]):.3f}, "
          f"residual check (pydrake symbolic) median {1e3 * np.median([r['check_s'] for r in recs]):.3f}")
    print(f"  wall incl. build_stages ({stage_d * 1e3:.1f} ms) / {steps}: {1e3 * wall_d / steps:.3f}; "
          f"all {REPEATS} runs: {[round(1e3 * w / steps, 3) for w in walls]}")

    # ---- pydrake without the rounding check (rho_{k+1} = beta rho_k) ----
    drake_funnel(problem, check=False)
    nc_runs = [drake_funnel(problem, check=False) for _ in range(REPEATS)]
    nc_walls = [r[3] for r in nc_runs]
    nc = nc_runs[int(np.argsort(nc_walls)[len(nc_walls) // 2])]
    nc_sdp = np.array([r["build_s"] + r["solve_s"] for r in nc[2]]) * 1e3
    nc_knot = np.array([r["knot_s"] for r in nc[2]]) * 1e3
    print(f"pydrake, no check: (a) build+Solve median {np.median(nc_sdp):.3f} mean {nc_sdp.mean():.3f}; "
          f"(b) whole knot median {np.median(nc_knot):.3f} mean {nc_knot.mean():.3f}; wall/{steps} runs "
          f"{[round(1e3 * w / steps, 3) for w in nc_walls]}")

    # ---- edlfunnel, same process, back to back, bench's timed_solve (3-knot warm-up each) ----
    cases = [
        ("edlfunnel multiplier_sos (Clarabel)", "multiplier_sos", {}),
        ("edlfunnel sampling_sos (ipm) [bench per_knot: stage=discrete]", "sampling_sos",
         dict(seed=0, progress=False)),
        ("edlfunnel sampling_sos (ipm, stage=paper)", "sampling_sos",
         dict(seed=0, progress=False, stage="paper")),
    ]
    results = {}
    for label, method, kw in cases:
        runs = [timed_solve(method, problem, **kw) for _ in range(REPEATS)]
        assert all(r.funnel is not None for r in runs), label
        per = [1e3 * r.wall_s / r.steps for r in runs]
        sdp_ms = [1e3 * r.funnel.timing["solver"] / r.steps for r in runs]
        j = int(np.argsort(per)[len(per) // 2])
        f = runs[j].funnel
        st = f.diagnostics["solve_time"].to_numpy(float)
        st = st[np.isfinite(st)] * 1e3
        results[label] = dict(per=float(np.median(per)), sdp=float(np.median(sdp_ms)), rho=f.rho, all=per,
                              sdp_med=float(np.median(st)), sdp_mean=float(st.mean()), order=f.options.order
                              if hasattr(f.options, "order") else None)
        print(f"{label}: per-knot ms runs {[round(x, 3) for x in per]}; order {results[label]['order']}; "
              f"per-knot solve_time median {np.median(st):.3f} mean {st.mean():.3f} ms")

    ref = results["edlfunnel multiplier_sos (Clarabel)"]["rho"]
    rows = [("pydrake multiplier SOS (" + "/".join(solvers) + ")", 1e3 * wall_d / steps, float(sdp.mean()),
             rho_d[-1], max_rel(rho_d, ref)),
            ("pydrake multiplier SOS, no check (level = beta)", 1e3 * nc[3] / steps, float(nc_sdp.mean()),
             nc[0][-1], max_rel(nc[0], ref))]
    for label, r in results.items():
        rows.append((label, r["per"], r["sdp"], r["rho"][-1], max_rel(r["rho"], ref)))
    print()
    print(f"Dubins (bench scenario('dubins')), {N} knots, {steps} steps; median of {REPEATS} timed runs")
    print(f"{'implementation':<64} {'per_knot_ms':>11} {'sdp_ms':>8} {'rho_final':>12} {'rho_rel_vs_mult':>15}")
    for name, per, s, rf, d in rows:
        print(f"{name:<64} {per:>11.3f} {s:>8.3f} {rf:>12.6g} {d:>15.2e}")
    print("per_knot_ms = whole funnel wall (incl. stage building) / steps, median of runs; sdp_ms = mean per knot: "
          "pydrake MathematicalProgram build + Solve, edlfunnel timing['solver'] / steps (cvxpy/ipm solve calls)")
    # Levels of pydrake vs multiplier_sos knot by knot, first few.
    print("rho pydrake / rho multiplier_sos at knots 0,10,...:",
          [round(float(rho_d[k] / ref[k]), 8) for k in range(0, N, 10)])

    # ---- the figures the bench reads, with the date and the machine of this run ----
    common = dict(problem="dubins", knots=N, date=datetime.date.today().isoformat(), machine=machine(),
                  drake=importlib.metadata.version("drake"), source="benchmarks/pydrake_reference.py")
    figures = pd.DataFrame([dict(implementation=rows[1][0], rounding_check=False, per_knot_ms=rows[1][1],
                                 sdp_ms=rows[1][2], **common),
                            dict(implementation=rows[0][0], rounding_check=True, per_knot_ms=rows[0][1],
                                 sdp_ms=rows[0][2], **common)], columns=PYDRAKE_COLUMNS)
    PYDRAKE_CSV.parent.mkdir(parents=True, exist_ok=True)
    figures.to_csv(PYDRAKE_CSV, index=False)
    print(f"wrote {PYDRAKE_CSV}")


if __name__ == "__main__":
    main()
