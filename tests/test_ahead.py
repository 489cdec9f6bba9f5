"""tests/helpers/ahead.py, the runs that test modules start ahead in worker processes: each
key gives its own job's result or raises its own job's error, in workers or in this process."""

from __future__ import annotations

import math
import operator
import os

import pytest

from tests.helpers.ahead import MAX_WORKERS, Runs, workers

JOBS = {"fact": (math.factorial, (20,)), "div": (operator.truediv, (1, 0)),
        "pow": (pow, (3, 4)), "unasked": (math.factorial, (5,))}


@pytest.mark.parametrize("jobs", ["2", "1"])
def test_each_key_gives_its_own_result_or_error(monkeypatch, jobs):
    monkeypatch.setenv("FSACTORS_TEST_JOBS", jobs)
    runs = Runs(JOBS, ["fact", "div", "pow"])
    try:
        assert (runs._pool is None) == (jobs == "1")
        assert runs.result("pow") == 81 and runs.result("fact") == math.factorial(20)
        for _ in range(2):  # the error again for each test that takes it
            with pytest.raises(ZeroDivisionError):
                runs.result("div")
        assert runs.result("unasked") == 120  # not started ahead: run here when asked
    finally:
        runs.close()


def test_workers_are_capped_by_the_jobs_and_the_setting(monkeypatch):
    monkeypatch.setenv("FSACTORS_TEST_JOBS", "3")
    assert [workers(n) for n in (0, 1, 2, 5)] == [1, 1, 2, 3]
    assert workers(5, cores_per_run=2) == 3  # the setting decides
    monkeypatch.delenv("FSACTORS_TEST_JOBS")
    assert 1 <= workers(1000) <= MAX_WORKERS and workers(1) == 1
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert workers(5) == 2 and workers(5, cores_per_run=2) == 1
