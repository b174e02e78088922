"""The second process changes where the Taylor models are computed, never what: the same bits either way."""

import threading
import time

import numpy as np
import pytest

import edlfunnel as ef
from edlfunnel.funnel.workers import ModelWorker, default_workers

fork = pytest.mark.skipif(default_workers() < 2, reason="needs a second core and fork")


def square(x):
    return np.asarray(x) ** 2


def failing(x):
    raise ArithmeticError(f"cannot do {x}")


@pytest.mark.parametrize("parallel", [False, True])
def test_results_come_back_for_their_handles_whatever_the_order(parallel):
    with ModelWorker(square, parallel) as worker:
        handles = [worker.submit(np.arange(3) + i) for i in range(5)]
        worker.discard(handles[1])
        assert worker.result(handles[3]).tolist() == [9, 16, 25]
        assert worker.result(handles[0]).tolist() == [0, 1, 4]
        assert worker.result(handles[4]).tolist() == [16, 25, 36]
    assert worker._process is None  # stopped on exit


def test_a_worker_error_is_raised_where_the_result_is_asked_for():
    with ModelWorker(failing, parallel=True) as worker:
        handle = worker.submit(7)
        with pytest.raises((RuntimeError, ArithmeticError), match="cannot do 7"):
            worker.result(handle)


@fork
def test_a_worker_blocked_on_a_large_unread_result_does_not_hold_up_the_exit():
    # 8 MB results fill the pipe: the worker blocks in send until terminated.
    with ModelWorker(lambda n: np.zeros(n), parallel=True) as worker:
        for _ in range(3):
            worker.submit(1_000_000)
        time.sleep(0.5)
        tic = time.perf_counter()
    assert time.perf_counter() - tic < 3.0


@fork
def test_many_large_requests_and_results_do_not_wait_for_each_other():
    # 40 requests of 1.6 MB, each answered with 1.6 MB: the worker blocks sending its first
    # result long before the solver has sent its last request, unless results are read as
    # they arrive (the deadlock a 300-knot shape-optimised Dubins funnel ran into).
    results = []

    def submit_all_then_collect():
        with ModelWorker(lambda a: a + 1.0, parallel=True) as worker:
            handles = [worker.submit(np.full(200_000, float(i))) for i in range(40)]
            results.extend(float(worker.result(h)[0]) for h in handles)

    thread = threading.Thread(target=submit_all_then_collect, daemon=True)
    thread.start()
    thread.join(timeout=60)
    assert not thread.is_alive(), "submit and the worker's send deadlocked"
    assert results == [i + 1.0 for i in range(40)]


@fork
@pytest.mark.parametrize("shapes", ["fixed", "optimized"])
def test_levels_are_bit_identical_with_and_without_the_worker(shapes):
    problem = ef.scenarios.msl_entry_funnel().segment(0, 30) if shapes == "fixed" else ef.scenarios.dubins()
    options = dict(order=2) if shapes == "fixed" else dict(shapes="optimized")
    serial = ef.sampling_sos(problem, workers=1, **options)
    parallel = ef.sampling_sos(problem, workers=2, **options)
    np.testing.assert_array_equal(serial.rho, parallel.rho)
    np.testing.assert_array_equal(serial.P, parallel.P)
    assert serial.certified and parallel.certified


def test_models_are_evaluated_about_once_per_knot():
    funnel = ef.sampling_sos(ef.scenarios.msl_entry_funnel().segment(0, 40), order=2, workers=1)
    evaluations = funnel.diagnostics["taylor_models"].to_numpy()[:-1]
    assert evaluations.min() >= 1 and evaluations.mean() <= 1.1


def test_a_time_limit_stops_before_a_step_with_the_steps_done():
    problem = ef.scenarios.dubins()
    with pytest.raises(ef.CertificateError, match="time limit of 1e-06 s") as caught:
        ef.sampling_sos(problem, time_limit=1e-6)
    assert caught.value.knot == 0 and caught.value.funnel is None
    start = time.perf_counter()
    with pytest.raises(ef.CertificateError, match="time limit") as caught:
        ef.sampling_sos(problem, shapes="optimized", time_limit=0.3)
    assert time.perf_counter() - start < 3.0
    partial = caught.value.funnel
    assert partial is not None and partial.n_knots == caught.value.knot + 1 and partial.certified
    with pytest.raises(ValueError, match="time_limit"):
        ef.SamplingSOSOptions(time_limit=0)


@fork
def test_output_bounds_are_the_same_with_the_worker():
    funnel = ef.sampling_sos(ef.scenarios.msl_entry_funnel().segment(0, 8), order=2)
    one = ef.scenarios.entry_output_bounds(funnel, ("heat_rate", "g_load"), workers=1).frame
    two = ef.scenarios.entry_output_bounds(funnel, ("heat_rate", "g_load"), workers=2).frame
    np.testing.assert_array_equal(one.bound.to_numpy(), two.bound.to_numpy())
