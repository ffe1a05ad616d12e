"""The worst case's two sequences of searches (fault-free, fault) run at once.

They read none of each other's points, so running them in two threads that share the
workers must give the answers of one thread, to the bit; a failure in one must stop the
other and be the error raised; Ctrl-C must end both. The local pool they share must
keep each caller's records apart and end every caller on abort.
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time

import pytest
from test_worstcase import TURN, PlantedBackend

from fddflight.evidence import LabelledEta, nominal_eta
from fddflight.execution.executor import LocalPool
from fddflight.fdd.traceset import Eta
from fddflight.scenario import load_scenario
from fddflight.worstcase import algorithm
from fddflight.worstcase.algorithm import in_parallel, worst_case

WAIT_S = 20.0  # what a test waits for the other thread before calling it a failure


@pytest.fixture(scope="module")
def turn():
    return load_scenario(TURN)


def _etas(scenario):
    return [nominal_eta(scenario), LabelledEta("tuned", Eta(0.01, 0.9, 0.2))]


def _answers(result):
    rows = json.dumps(result.rows, sort_keys=True, default=repr)
    logs = [{k: v for k, v in s.as_dict().items() if k != "seconds"} for s in result.searches]
    points = sorted(
        (p.run_id, p.found_by, json.dumps(p.metrics, sort_keys=True))
        for p in result.archive.points.values()
    )
    return rows, logs, points


def _serial(fns, abort):
    return [fn() for fn in fns]


def test_two_lanes_give_the_answers_of_one_thread(turn, monkeypatch):
    both = worst_case(turn, _etas(turn), PlantedBackend(turn))
    monkeypatch.setattr(algorithm, "in_parallel", _serial)
    one = worst_case(turn, _etas(turn), PlantedBackend(turn))
    assert _answers(both) == _answers(one)
    assert both.archive.requested == one.archive.requested
    assert [s.criterion for s in both.searches] == ["J_f", "J_f", "J_d", "C_DT", "J_d", "C_DT"]


class _MeetingBackend(PlantedBackend):
    """The first fault-free batch waits until a fault batch is being measured too."""

    def __init__(self, scenario):
        super().__init__(scenario)
        self.fault_entered = threading.Event()
        self.met = False
        self.searching = False

    def measure(self, runs, etas, jth):
        if self.searching and any(r.fault is not None for r in runs):
            self.fault_entered.set()
        elif self.searching and not self.met:
            self.met = self.fault_entered.wait(WAIT_S)
        return super().measure(runs, etas, jth)


def test_the_fault_free_and_fault_searches_measure_at_once(turn, monkeypatch):
    backend = _MeetingBackend(turn)
    original = algorithm._search

    def search(*args, **kwargs):  # the grid is measured before, in the calling thread
        backend.searching = True
        return original(*args, **kwargs)

    monkeypatch.setattr(algorithm, "_search", search)
    worst_case(turn, _etas(turn), backend)
    assert backend.met, "no fault batch was measured while a fault-free one waited"


class _FailingBackend(PlantedBackend):
    """Fault batches fail on the third call; after abort() every call is interrupted."""

    def __init__(self, scenario):
        super().__init__(scenario)
        self.fault_calls = 0
        self.free_calls = 0
        self.aborted = threading.Event()

    def abort(self):
        self.aborted.set()

    def measure(self, runs, etas, jth):
        fault = any(r.fault is not None for r in runs)
        self.free_calls += not fault
        if self.aborted.is_set():
            raise KeyboardInterrupt
        if fault:
            self.fault_calls += 1
            if self.fault_calls == 3:
                raise RuntimeError("the store is gone")
        else:
            time.sleep(0.005)  # a fault-free batch takes longer, as 60 s runs do
        return super().measure(runs, etas, jth)


def test_a_failing_lane_stops_the_other_and_its_error_is_raised(turn):
    whole = _FailingBackend(turn)
    whole.fault_calls = -(10**9)  # never fails
    worst_case(turn, _etas(turn), whole)
    backend = _FailingBackend(turn)
    with pytest.raises(RuntimeError, match="the store is gone"):
        worst_case(turn, _etas(turn), backend, abort=backend.abort)
    assert backend.aborted.is_set()
    # the fault-free lane stopped at its next batch instead of searching on to its end
    assert backend.free_calls < whole.free_calls / 2, (backend.free_calls, whole.free_calls)


class _CountingBackend(PlantedBackend):
    """Records how many measure() calls overlap."""

    def __init__(self, scenario, concurrent):
        super().__init__(scenario)
        self.concurrent = concurrent
        self.inside = 0
        self.most = 0
        self.lock = threading.Lock()

    def measure(self, runs, etas, jth):
        with self.lock:
            self.inside += 1
            self.most = max(self.most, self.inside)
        try:
            time.sleep(0.002)
            return super().measure(runs, etas, jth)
        finally:
            with self.lock:
                self.inside -= 1


def test_a_backend_that_cannot_overlap_batches_gets_them_one_at_a_time(turn):
    serial = _CountingBackend(turn, concurrent=False)
    one = worst_case(turn, _etas(turn), serial)
    assert serial.most == 1
    both = _CountingBackend(turn, concurrent=True)
    two = worst_case(turn, _etas(turn), both)
    assert both.most == 2
    assert _answers(one) == _answers(two)


def test_ctrl_c_while_the_lanes_run_aborts_them_and_is_raised():
    stopped = threading.Event()
    running = threading.Barrier(2, timeout=WAIT_S)
    ended = []

    def lane(name, interrupt):
        def run():
            running.wait()  # Ctrl-C once both lanes run
            if interrupt:
                signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            got = stopped.wait(WAIT_S)
            ended.append(name)
            if not got:
                return "never aborted"
            raise KeyboardInterrupt  # what an aborted batch raises

        return run

    # Ctrl-C as a terminal gives it, whatever an earlier test of this process left: the
    # default handler, SIGINT not blocked in the main thread (seen once in a full run:
    # the SIGINT raised nothing and both lanes waited their 20 s out)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    try:
        if signal.SIGINT in mask and signal.SIGINT in signal.sigpending():
            signal.sigtimedwait({signal.SIGINT}, 0)  # a stale one, not this test's
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            in_parallel([lane("free", True), lane("fault", False)], stopped.set)
        assert stopped.is_set() and sorted(ended) == ["fault", "free"]
        assert time.perf_counter() - t0 < WAIT_S / 2
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, signal.default_int_handler if old is None else old)


def test_in_parallel_raises_the_failure_not_the_interruption_it_caused():
    gate = threading.Event()

    def fails():
        raise ValueError("first")

    def interrupted():
        gate.wait(WAIT_S)
        raise KeyboardInterrupt

    with pytest.raises(ValueError, match="first"):
        in_parallel([interrupted, fails], gate.set)
    assert in_parallel([lambda: 1, lambda: math.inf], lambda: None) == [1, math.inf]


# ------------------------------------------------------------------ the shared local pool


def _echo(payload):  # a task body: a record from its payload
    return {"run_id": payload, "status": "ok", "pid": os.getpid()}


def _sleepy(payload):
    time.sleep(0.5)
    return {"run_id": payload, "status": "ok"}


def _crashes_on_x(payload):
    if payload == "x":
        os._exit(7)  # a worker death (a segfault, an OOM kill)
    time.sleep(0.05)
    return {"run_id": payload, "status": "ok"}


def _lost(run_id, payload, reason):
    return {"run_id": run_id, "status": "error", "reason": reason}


def test_a_worker_death_under_two_callers_costs_only_the_culprit():
    with LocalPool(2, _crashes_on_x) as pool:
        got: dict[str, list] = {"a": [], "b": []}
        tasks = {
            "a": [("x", "x")] + [(f"a{i}", f"a{i}") for i in range(15)],
            "b": [(f"b{i}", f"b{i}") for i in range(16)],
        }

        def batch(name):
            return pool.run(tasks[name], got[name].append, _lost)

        in_parallel([lambda: batch("a"), lambda: batch("b")], pool.abort)
        after = []
        pool.run([("c", "c")], after.append, _lost)  # a new pool for the next call
    status = {r["run_id"]: r["status"] for name in "ab" for r in got[name]}
    assert status.pop("x") == "error"
    assert set(status) == {f"a{i}" for i in range(15)} | {f"b{i}" for i in range(16)}
    assert set(status.values()) == {"ok"}
    assert [r["status"] for r in after] == ["ok"] and not pool.aborted


def test_two_threads_share_one_pool_and_get_their_own_records():
    with LocalPool(2, _echo) as pool:
        got: dict[str, list] = {"a": [], "b": []}

        def batch(name):
            tasks = [(f"{name}{i}", f"{name}{i}") for i in range(40)]
            return pool.run(tasks, got[name].append, lambda *a: {})

        summaries = in_parallel([lambda: batch("a"), lambda: batch("b")], lambda: None)
    assert [s.counts for s in summaries] == [{"ok": 40}, {"ok": 40}]
    for name in "ab":
        assert sorted(r["run_id"] for r in got[name]) == sorted(f"{name}{i}" for i in range(40))
    assert pool.started == 1


def test_abort_from_another_thread_interrupts_a_batch_in_flight_and_every_later_one():
    with LocalPool(2, _sleepy) as pool:
        pool.run([("warm", "warm")], lambda r: None, None)  # started: its start is not timed
        timer = threading.Timer(1.0, pool.abort)
        timer.start()
        t0 = time.perf_counter()
        summary = pool.run([(f"r{i}", f"r{i}") for i in range(20)], lambda r: None, None)
        took = time.perf_counter() - t0
        timer.join()
        assert summary.interrupted and summary.done < 20
        assert took < 4.0  # 20 tasks of 0.5 s on 2 workers would take 5 s
        later = pool.run([("x", "x")], lambda r: None, None)
        assert later.interrupted and later.done == 0
