"""Monte Carlo funnel: the envelope of simulated closed-loop trajectories, in chunks, in-process or on Dask.

Initial deviations are drawn from the initial ellipsoid (half on its boundary, half
uniformly inside), disturbances from W (half on its boundary, half inside, held constant
along each trajectory by default, or drawn anew for every window of
``disturbance_window`` knot intervals: the disturbance model of the funnel it is compared
with), and every trajectory is simulated with the full nonlinear
dynamics under the controller of :func:`~edlfunnel.trajectory.simulate_closed_loop`
(default ``"tracking"``: u = u*_k − K_k (x − x*(t)) with the reference integrated inside
the step). ρ_k is the largest V_k seen at knot k. The result is an estimate from inside,
never a certificate: it is what the SOS funnel must contain.

When to use what
----------------
``monte_carlo(problem)`` runs in-process, :data:`IN_PROCESS_CHUNK` trajectories at a time
(so that 10⁶ trajectories need no more memory than 10⁵). Pass a Dask
``distributed.Client`` as ``client=`` to run the chunks on its workers instead: a
``LocalCluster`` on a laptop, dask-jobqueue on an HPC scheduler, or a Kubernetes cluster
all serve the same call. A cluster pays off from about 10⁵ trajectories of the entry
(each takes ~0.3 ms to simulate); below that, starting the tasks costs more than it saves.

Layout-independent random streams
---------------------------------
The trajectories are numbered 0 … S − 1 and grouped in fixed blocks of
:data:`BLOCK_SIZE`. Block b draws its initial states and disturbances from its own
stream, the b-th child of ``numpy.random.SeedSequence(seed).spawn(n_blocks)``. A chunk
(the unit of work of a task) is a whole number of consecutive blocks, so the trajectory
numbered i is the same whatever ``chunk_size``, the number of workers, or the order in
which chunks finish; each chunk returns only its per-knot maximum of V_k and the global
index of the sample attaining it, and the maxima merge (ties to the lower index, as in
one big run) into exactly the levels of a single run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Optional

import numpy as np

from .._checks import random_start
from ..progress import progress_bar
from ..trajectory import closed_loop_step
from .._threads import single_blas_thread
from .options import MonteCarloOptions, with_overrides
from .result import Funnel, empty_record, funnel_timing

__all__ = ["monte_carlo", "sampled_disturbances", "worker_config", "BLOCK_SIZE", "IN_PROCESS_CHUNK", "CLIENT_CHUNK", "TRAJECTORY_LIMIT",
           "WORKER_ENVIRONMENT"]

#: Trajectories per random stream: the unit of reproducibility (chunks are whole blocks).
BLOCK_SIZE = 1_000
#: Default chunk in-process: bounds the memory of the simulation (a few hundred MB for the entry).
IN_PROCESS_CHUNK = 100_000
#: Default chunk per Dask task: 40 tasks for 10⁶ trajectories, a few seconds each for the
#: entry, enough to balance the workers while the per-task overhead (~10 ms) stays negligible.
#: Smaller runs are cut so that every worker thread gets two tasks.
CLIENT_CHUNK = 25_000
#: Largest ``keep_trajectories`` result accepted, in bytes of float64 states.
TRAJECTORY_LIMIT = 2 * 1024**3
#: Environment of Dask worker processes that run the chunks (None: unset). Dask's nanny starts
#: its workers with MALLOC_TRIM_THRESHOLD_=65536, which turns off glibc's adaptive mmap
#: threshold: every temporary above 128 kB of a chunk is then mapped and unmapped again, and
#: a chunk takes twice as long (measured: 10.0 s on a worker against 4.9 s in-process for
#: 25 000 entry trajectories, 9.2 s in a plain process with that variable). Unset, the
#: workers run at the in-process speed.
WORKER_ENVIRONMENT = {"MALLOC_TRIM_THRESHOLD_": None}


def worker_config():
    """Dask configuration for the worker processes of a cluster that runs these chunks.

    Pass it to ``dask.config.set`` around the creation of the cluster (it sets
    :data:`WORKER_ENVIRONMENT` in the nanny's ``pre-spawn-environ``); other clusters
    (dask-jobqueue, Kubernetes) take the same variables in their worker environment.

    Returns
    -------
    dict

    Examples
    --------
    >>> worker_config()
    {'distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_': None}
    """
    return {f"distributed.nanny.pre-spawn-environ.{name}": value for name, value in WORKER_ENVIRONMENT.items()}


@dataclasses.dataclass(frozen=True)
class _ChunkResult:
    """What one chunk returns to be merged: per-knot peaks of V_k and where they occur.

    Attributes
    ----------
    start : int
        Global index of the chunk's first trajectory.
    peak : ndarray, shape (N,)
        max over the chunk of V_k.
    argmax : ndarray of int, shape (N,)
        Global index of the first trajectory attaining ``peak``.
    states : ndarray, shape (N, c, n) or None
        The chunk's trajectories (absolute states), when kept.
    """

    start: int
    peak: np.ndarray
    argmax: np.ndarray
    states: Optional[np.ndarray]


def _draw(ellipsoid, count, rng):
    boundary = count // 2
    return np.concatenate([ellipsoid.sample_boundary(boundary, rng), ellipsoid.sample_interior(count - boundary, rng)])


def _values(deviation, P):
    """½ x̄ᵀ P x̄ for the rows of ``deviation`` (S, n), by elementwise operations only.

    Unlike a BLAS product, whose kernels may group rows differently for different S, this
    gives every row the same bits however many rows are evaluated together, so that the
    merged maxima equal those of one big run exactly.
    """
    count, n = deviation.shape
    outer = (deviation[:, :, None] * deviation[:, None, :]).reshape(count, n * n)
    return 0.5 * (outer * P.reshape(1, n * n)).sum(axis=1)


def _simulate_chunk(problem, start, streams, counts, controller, substeps, keep, window=None):
    """Simulate the blocks of one chunk and reduce them to what the merge needs.

    A pure function of its arguments (Dask may run it again after losing a worker).

    Parameters
    ----------
    problem : FunnelProblem
    start : int
        Global index of the first trajectory of the chunk.
    streams : list of numpy.random.SeedSequence
        One per block of the chunk.
    counts : list of int
        Trajectories of every block.
    controller : str
    substeps : int
    keep : bool
        Return the states too.
    window : int, optional
        Knot intervals per draw of w (``None``: one draw for the whole flight).

    Returns
    -------
    _ChunkResult

    Raises
    ------
    FloatingPointError
        If a trajectory becomes non-finite (naming it and the knot).
    """
    with single_blas_thread():  # on a cluster too: a worker per core, each with one BLAS thread
        return _simulate_blocks(problem, start, streams, counts, controller, substeps, keep, window)


def _block_draws(problem, streams, counts, window):
    """Initial deviations (S, n) and the disturbance draws (windows, S, p) of some blocks, or None without w.

    One draw of w per window; the first is the draw of a constant w, so a trajectory's first
    window is the same whatever the window length.
    """
    n_windows = 1 if window is None else math.ceil((problem.n_knots - 1) / window)
    offsets, disturbances = [], []
    for stream, count in zip(streams, counts):
        rng = np.random.default_rng(stream)
        offsets.append(_draw(problem.initial_set, count, rng))
        if problem.system.p:
            disturbances.append(np.stack([_draw(problem.disturbance_set, count, rng) for _ in range(n_windows)]))
    return np.concatenate(offsets), (np.concatenate(disturbances, axis=1) if problem.system.p else None)


def _simulate_blocks(problem, start, streams, counts, controller, substeps, keep, window=None):
    reference, system = problem.reference, problem.system
    N = problem.n_knots
    offsets, draws = _block_draws(problem, streams, counts, window)
    x = reference.x[0] + offsets
    states = np.empty((N, x.shape[0], system.n)) if keep else None
    peak, argmax = np.empty(N), np.empty(N, dtype=np.int64)
    for k in range(N):
        if k:
            w = None if draws is None else draws[0 if window is None else (k - 1) // window]
            x = closed_loop_step(system, reference, problem.K, k - 1, x, w, controller, substeps)
        finite = np.isfinite(x).all(axis=1)
        if not finite.all():
            bad = start + int(np.argmin(finite))
            raise FloatingPointError(f"Monte Carlo trajectory {bad} became non-finite at knot {k}")
        values = _values(x - reference.x[k], problem.P[k])
        argmax[k] = int(values.argmax())
        peak[k] = values[argmax[k]]
        if keep:
            states[k] = x
    return _ChunkResult(start, peak, start + argmax, states)


def _root_sequence(seed):
    """The SeedSequence whose children are the block streams, and the record that repeats the run.

    An integer (or ``None``, recorded as fresh entropy) is the SeedSequence's entropy; a
    Generator or a recorded generator state gives 128 bits of entropy drawn from it, so
    the Generator is advanced and its state on entry is what the result records.
    """
    rng, record = random_start(seed)
    if isinstance(record, int):
        return np.random.SeedSequence(record), record
    return np.random.SeedSequence(rng.integers(0, 2**32, size=4, dtype=np.uint64).tolist()), record


def _chunks(n_trajectories, chunk_size, root):
    """(start, streams, counts) of every chunk: whole blocks of BLOCK_SIZE, chunk_size rounded up to blocks."""
    n_blocks = math.ceil(n_trajectories / BLOCK_SIZE)
    streams = root.spawn(n_blocks)
    counts = [min(BLOCK_SIZE, n_trajectories - b * BLOCK_SIZE) for b in range(n_blocks)]
    per_chunk = max(1, math.ceil(chunk_size / BLOCK_SIZE))
    return [(b * BLOCK_SIZE, streams[b:b + per_chunk], counts[b:b + per_chunk]) for b in range(0, n_blocks, per_chunk)]


def _default_chunk(n_trajectories, client):
    """:data:`IN_PROCESS_CHUNK` in-process; on a client :data:`CLIENT_CHUNK`, or less so that every worker thread gets two tasks."""
    if client is None:
        return IN_PROCESS_CHUNK
    threads = sum(client.nthreads().values())  # 0 for an adaptive cluster still without workers
    return min(CLIENT_CHUNK, math.ceil(n_trajectories / (2 * threads))) if threads else CLIENT_CHUNK


def _merge(results, N):
    """Per-knot maximum and its global sample index over chunks; ties go to the lower index."""
    peak, argmax = np.full(N, -np.inf), np.zeros(N, dtype=np.int64)
    for result in sorted(results, key=lambda r: r.start):
        better = result.peak > peak  # strict: an equal later value keeps the earlier sample, like argmax
        peak[better] = result.peak[better]
        argmax[better] = result.argmax[better]
    return peak, argmax


def _run_in_process(problem, chunks, run, bar):
    results = []
    for start, streams, counts in chunks:
        results.append(_simulate_chunk(problem, start, streams, counts, *run))
        bar.update(sum(counts))
    return results


def _run_on_client(client, problem, chunks, run, bar):
    from distributed import as_completed

    # Broadcast: scattered data has no lineage, so a copy on every worker keeps the
    # problem available when one of them is lost (a restarted worker copies it from another).
    # hash=False: a key of its own per call, so that one call releasing its copy cannot
    # race another call scattering the same problem.
    shared = client.scatter(problem, broadcast=True, hash=False)
    # pure (the default): a chunk is a deterministic function of its arguments, so a task
    # re-run after a lost worker returns the same chunk.
    futures = [client.submit(_simulate_chunk, shared, start, streams, counts, *run) for start, streams, counts in chunks]
    sizes = {future.key: sum(counts) for future, (_, _, counts) in zip(futures, chunks)}
    results = []
    try:
        for future in as_completed(futures):
            results.append(future.result())  # raises the chunk's error, or that it was cancelled
            bar.update(sizes[future.key])
    except BaseException:
        client.cancel(futures)  # a chunk failed (or the user interrupted): stop the others
        raise
    return results


def _check_client(client):
    if not all(hasattr(client, name) for name in ("submit", "scatter", "cancel", "nthreads")):
        raise TypeError(f"client must be a dask distributed.Client (or None to run in-process), "
                        f"got {type(client).__name__}")
    if getattr(client, "asynchronous", False):
        raise ValueError("client must be a synchronous distributed.Client (asynchronous=False)")


def sampled_disturbances(funnel):
    """The disturbance of every trajectory of a Monte Carlo funnel on every knot interval, drawn again from its seed.

    The draws are a function of the seed record, the number of trajectories and the
    disturbance window alone (the layout-independent streams of the module docstring),
    so they are regenerated without simulating anything: what the loads of the sample
    trajectories need, say (:func:`~edlfunnel.scenarios.entry_envelope`).

    Parameters
    ----------
    funnel : Funnel
        Returned by :func:`monte_carlo` (with its ``problem``).

    Returns
    -------
    ndarray, shape (N − 1, S, p)
        w of trajectory s over the interval k → k + 1 (physical units of the system).

    Raises
    ------
    ValueError
        If ``funnel`` is not a Monte Carlo funnel, or its system has no disturbance.

    Examples
    --------
    >>> import edlfunnel as ef
    >>> problem = ef.scenarios.dubins(n_knots=5, wind=0.1)
    >>> run = monte_carlo(problem, n_trajectories=100, seed=2, disturbance_window=2)
    >>> w = sampled_disturbances(run)
    >>> w.shape, bool((w[0] == w[1]).all() and (w[1] != w[2]).any())
    ((4, 100, 2), True)
    """
    if funnel.method != "monte_carlo" or funnel.problem is None:
        raise ValueError(f"funnel must come from monte_carlo (with its problem), got method={funnel.method!r}")
    problem, options = funnel.problem, funnel.options
    if not problem.system.p:
        raise ValueError("the funnel's system has no disturbance")
    root, _ = _root_sequence(funnel.seed)
    window = options.disturbance_window
    draws = [_block_draws(problem, streams, counts, window)[1]
             for _, streams, counts in _chunks(options.n_trajectories, IN_PROCESS_CHUNK, root)]
    draws = np.concatenate(draws, axis=1)  # (windows, S, p)
    intervals = np.arange(problem.n_knots - 1)
    return draws[np.zeros_like(intervals) if window is None else intervals // window]


def monte_carlo(problem, options=None, *, client=None, **overrides):
    """Monte Carlo envelope of the closed loop in the funnel's metric.

    Parameters
    ----------
    problem : FunnelProblem
    options : MonteCarloOptions, optional
        See :class:`~.options.MonteCarloOptions` (n_trajectories, seed, controller, substeps,
        keep_trajectories, chunk_size, progress, disturbance_window).
    client : distributed.Client, optional
        Run the chunks as tasks on this Dask cluster (any: ``LocalCluster``,
        dask-jobqueue, Kubernetes); default in-process, one chunk after another. The
        problem is scattered to the workers once; the result is the same either way.
        Default chunks: :data:`IN_PROCESS_CHUNK` trajectories in-process, and on a client
        :data:`CLIENT_CHUNK` per task, or fewer so that every worker thread gets two tasks.
    **overrides
        Options given by name, e.g. ``monte_carlo(problem, n_trajectories=1000, seed=3)``.

    Returns
    -------
    Funnel
        ``method="monte_carlo"``, ``guarantee="none"`` (an estimate from inside);
        ``diagnostics`` holds, per knot, the number of trajectories and the index (0 … S − 1)
        of the trajectory that attains ρ_k. ``seed`` is the record that repeats the run
        (whatever the chunks or the cluster); ``timing`` has the keys of
        :data:`~.result.TIMING_KEYS`, with ``"solver"`` 0.0 (no SDP) and ``"stages"`` the
        simulation (s).
        ``trajectories`` (N, S, n) when ``keep_trajectories``.

    Raises
    ------
    ValueError
        If ``keep_trajectories`` would keep more than :data:`TRAJECTORY_LIMIT` bytes.
    TypeError
        If ``client`` is not a Dask client.
    FloatingPointError
        If a trajectory becomes non-finite (naming the trajectory and the knot).

    Notes
    -----
    Trajectory i is drawn from block ⌊i / B⌋ (B = :data:`BLOCK_SIZE`), whose stream is
    child ⌊i / B⌋ of ``SeedSequence(seed).spawn(⌈S / B⌉)``; chunks are whole blocks, so
    neither ``chunk_size`` nor the workers change any trajectory, and

    .. math::

        \\rho_k = \\max_{c} \\max_{i \\in c} V_k(x_{k,i} - x^*_k)

    merged over chunks c equals the maximum over all S samples.

    Examples
    --------
    >>> from edlfunnel.scenarios import dubins
    >>> problem = dubins(n_knots=11)
    >>> one = monte_carlo(problem, n_trajectories=3000, seed=1, keep_trajectories=False)
    >>> split = monte_carlo(problem, n_trajectories=3000, seed=1, chunk_size=1000, keep_trajectories=False)
    >>> bool((one.rho == split.rho).all())
    True
    """
    options = with_overrides(MonteCarloOptions, options, overrides)
    if client is not None:
        _check_client(client)
    start = time.perf_counter()
    N, n, n_trajectories = problem.n_knots, problem.system.n, options.n_trajectories
    if options.keep_trajectories and N * n_trajectories * n * 8 > TRAJECTORY_LIMIT:
        raise ValueError(f"keep_trajectories=True would keep {N} x {n_trajectories} x {n} float64 states "
                         f"({N * n_trajectories * n * 8 / 1e9:.1f} GB, above the {TRAJECTORY_LIMIT / 1e9:.1f} GB "
                         "limit): pass keep_trajectories=False (the levels do not need them) or fewer n_trajectories")
    root, seed = _root_sequence(options.seed)
    chunks = _chunks(n_trajectories, options.chunk_size or _default_chunk(n_trajectories, client), root)
    run = (options.controller, options.substeps, options.keep_trajectories, options.disturbance_window)
    bar = progress_bar(total=n_trajectories, description="Monte Carlo", progress=options.progress)
    try:
        if client is None:
            results = _run_in_process(problem, chunks, run, bar)
        else:
            results = _run_on_client(client, problem, chunks, run, bar)
    finally:
        bar.close()
    peak, argmax = _merge(results, N)
    # rho_1 of the samples can be below the exact lambda_max; never report a zero level.
    rho = np.maximum(peak, np.finfo(float).tiny)
    records = []
    for k in range(N):
        row = empty_record()
        row.update(status="sampled", trajectories=n_trajectories, argmax_trajectory=int(argmax[k]))
        records.append(row)
    trajectories = None
    if options.keep_trajectories:
        trajectories = np.concatenate([r.states for r in sorted(results, key=lambda r: r.start)], axis=1)
    where = "in-process" if client is None else "on a Dask client"
    held = ("w held over the flight" if options.disturbance_window is None else
            "a new w every knot interval" if options.disturbance_window == 1 else
            f"a new w every {options.disturbance_window} knot intervals")
    return Funnel(
        t=problem.t, rho=rho, P=problem.P, reference=problem.reference, method="monte_carlo", certified=False,
        guarantee="none", success=True,
        message=(f"envelope of {n_trajectories} simulated trajectories (an inner estimate, {held}), "
                 f"{len(chunks)} chunk(s) {where}"),
        records=records, options=options, seed=seed,
        timing=funnel_timing(time.perf_counter() - start),
        problem=problem, trajectories=trajectories,
    )
