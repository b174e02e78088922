"""A second process that computes the Taylor models of the next steps while this one solves SDPs.

A forward funnel is a chain: step k needs ρ_k, which the SDP of step k − 1 gives. The
Taylor models of the steps ahead do not wait for it: they are evaluated at *predicted*
levels (a model computed at a level ρ_g serves every ρ in [ρ_g / 1.5, ρ_g],
:meth:`~.stage.DiscreteStage.model`). :class:`ModelWorker` evaluates such batches in a
forked process, one BLAS thread each, while the solver's own process runs the SDPs of the
current steps, so that the two cores share the work. Which batches are evaluated, and at
which levels, is decided by the solver alone (:class:`~.sampling_sos._LevelPredictor`):
the worker only changes where they are computed, so the levels are bit-identical to a run
without it (``workers=1``), which evaluates the same batches in its own process when they
are first needed.

On a platform without ``fork``, in a daemonic process (a Dask worker, a multiprocessing
pool), or with ``workers=1``, :class:`ModelWorker` computes in process; nothing else
changes.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import threading
import traceback

import numpy as np

from .._threads import single_blas_thread

__all__ = ["ModelWorker", "default_workers"]


def default_workers():
    """2 where a second core and ``fork`` exist, else 1 (the default of ``SamplingSOSOptions.workers``).

    Returns
    -------
    int
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return 2 if cores >= 2 and _can_fork() else 1


def _can_fork():
    """Whether this process may fork a worker: ``fork`` exists and it is not itself a daemon.

    Daemonic processes (a Dask worker's, a multiprocessing pool's) may not have children.
    """
    return "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon


def _serve(connection, compute, parent_end):
    """The worker's loop: (key, arguments) in, (key, result or error text) out, until None."""
    parent_end.close()  # the forked copy of the solver's end: the solver's reader sees EOF when this process ends
    with single_blas_thread():
        while True:
            request = connection.recv()
            if request is None:
                break
            key, arguments = request
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    connection.send((key, compute(*arguments), None))
            except Exception:  # handed back to the solver, which raises it there
                connection.send((key, None, traceback.format_exc()))
    connection.close()


class ModelWorker:
    """Batches of step Taylor models computed in a forked process, or on demand in this one.

    Parameters
    ----------
    compute : callable
        ``compute(*arguments)`` returns one batch's result (a pure function: the forked
        process inherits it, nothing is pickled but the arguments and results).
    parallel : bool
        Use a second process (when ``fork`` is available); else compute on :meth:`result`.

    Notes
    -----
    Use it as a context manager: the process is stopped on exit, also after an error.
    """

    def __init__(self, compute, parallel):
        self.compute = compute
        self.parallel = bool(parallel) and _can_fork()
        self._requests, self._results, self._discarded, self._next = {}, {}, set(), 0
        self._process = self._connection = self._reader = None
        self._arrived = queue.Queue()
        self.computed = 0  # batches computed, here or there (discarded ones included)

    def __enter__(self):
        if self.parallel:
            context = multiprocessing.get_context("fork")
            self._connection, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(child, self.compute, self._connection),
                                         daemon=True)
            self._process.start()
            child.close()
            # Results are read as they arrive, whatever this process is doing: otherwise a
            # submit blocked on a full pipe and the worker blocked sending a result wait
            # for each other for ever.
            self._reader = threading.Thread(target=self._read, daemon=True)
            self._reader.start()
        return self

    def _read(self):
        """The reader thread: every message of the worker into the queue, until the pipe closes."""
        try:
            while True:
                self._arrived.put(self._connection.recv())
        except (EOFError, OSError):
            self._arrived.put(None)

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        """Stop the worker process at once (idempotent); batches still queued are dropped.

        Not a polite stop: a worker may be busy with batches nobody will use, so it is
        terminated rather than asked to finish.
        """
        if self._process is not None:
            self._process.terminate()
            self._process.join()
            self._reader.join(timeout=5.0)  # the closed pipe ends its recv (a daemon thread, if another fork holds it open)
            self._connection.close()
            self._process = self._connection = self._reader = None

    def submit(self, *arguments):
        """Queue one batch; returns its handle for :meth:`result` or :meth:`discard`."""
        key = self._next
        self._next += 1
        self._requests[key] = arguments
        if self._process is not None:
            self._connection.send((key, arguments))
        return key

    def result(self, key):
        """The batch's result: waiting for the worker, or computing it now."""
        if key in self._results:
            return self._results.pop(key)
        arguments = self._requests.pop(key)
        if self._process is None:
            self.computed += 1
            with np.errstate(over="ignore", invalid="ignore"):
                return self.compute(*arguments)
        while True:
            message = self._arrived.get()
            if message is None:
                raise RuntimeError("the model worker stopped before it returned a result")
            done, value, error = message
            self.computed += 1
            self._requests.pop(done, None)
            if done in self._discarded:
                self._discarded.discard(done)
                continue
            if error is not None:
                raise RuntimeError(f"the model worker failed:\n{error}")
            if done == key:
                return value
            self._results[done] = value

    def discard(self, key):
        """Forget a batch that will not be used (the worker may still compute it; its result is dropped)."""
        self._results.pop(key, None)
        if self._process is None:
            self._requests.pop(key, None)
        elif key in self._requests:
            self._discarded.add(key)
