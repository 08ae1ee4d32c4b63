"""The timing helpers of benchmarks/timing.py: alternating rounds, their min and median,
thread counts, and the rows' ratios, with fake functions and a fake clock."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import timing  # noqa: E402  (benchmarks/ is not a package)


class FakeClock:
    """time.perf_counter advanced by the fake functions themselves."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def spend(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch) -> FakeClock:
    fake = FakeClock()
    monkeypatch.setattr(timing.time, "perf_counter", fake)
    return fake


def test_alternating_rounds_call_in_turn_and_give_min_and_median(clock):
    calls = []
    costs = {"a": iter([3.0, 1.0, 2.0, 5.0]), "b": iter([10.0, 30.0, 20.0, 40.0])}

    def make(name):
        def function():
            calls.append(name)
            clock.spend(next(costs[name]))
            return name + str(len(calls))

        return function

    rounds = timing.best_of_alternating([make("a"), make("b")], 4)
    assert calls == ["a", "b"] * 4
    assert rounds.times == [[3.0, 1.0, 2.0, 5.0], [10.0, 30.0, 20.0, 40.0]]
    assert rounds.mins == [1.0, 10.0]
    assert rounds.medians == [2.5, 25.0]  # even count: the mean of the middle two
    assert rounds.values == ["a7", "b8"]  # each function's last value


def test_setups_are_untimed_and_passed_and_values_can_be_dropped(clock):
    def setup():
        clock.spend(100.0)  # untimed
        return 7

    def function(value):
        clock.spend(value)
        return value

    rounds = timing.best_of_alternating(
        [function, lambda: clock.spend(1.0)], 3, setups=[setup, None], keep_values=False
    )
    assert rounds.times == [[7.0] * 3, [1.0] * 3]
    assert rounds.medians == [7.0, 1.0]
    assert rounds.values == [None, None]


def test_alternating_rounds_refuse_bad_arguments():
    with pytest.raises(ValueError, match="at least 1"):
        timing.best_of_alternating([lambda: None], 0)
    with pytest.raises(ValueError, match="setups"):
        timing.best_of_alternating([lambda: None], 1, setups=[None, None])


def test_thread_counts_and_their_environment(monkeypatch):
    assert timing.parse_threads("all,1") == [None, 1]
    assert timing.parse_threads(" 2 ") == [2]
    for bad in ("", "0", "two", "all,-1"):
        with pytest.raises(ValueError):
            timing.parse_threads(bad)
    monkeypatch.setattr(timing, "usable_cpus", lambda: 4)
    one = timing.thread_environment(1, {"PATH": "/bin"})
    assert one["PATH"] == "/bin"
    assert all(one[name] == "1" for name in timing.THREAD_VARIABLES)
    every = timing.thread_environment(None, {"OPENBLAS_NUM_THREADS": "3"})
    assert every["RAYON_NUM_THREADS"] == every["OMP_NUM_THREADS"] == "4"
    assert every["OPENBLAS_NUM_THREADS"] == "3"  # BLAS keeps its own default
    assert timing.has_threads(1, one) and not timing.has_threads(None, one)
    assert timing.has_threads(None, every) and not timing.has_threads(1, every)


def test_a_matching_thread_count_runs_here_and_writes_its_rows(monkeypatch, tmp_path):
    monkeypatch.setattr(timing, "usable_cpus", lambda: 2)
    for name, value in timing.thread_environment(1, {}).items():
        monkeypatch.setenv(name, value)
    path = tmp_path / "rows.json"
    rows = timing.for_each_thread_count(
        "1", lambda: [timing.row("c", "1", "f()", "x", [2.0, 1.0])], str(path)
    )
    assert rows[0]["pool"] == "1" and rows[0]["min"] == 1.0 and rows[0]["median"] == 1.5
    assert json.loads(path.read_text()) == rows


def test_ratios_pair_each_baseline_with_its_project_row_of_the_same_run():
    rows = [
        {**timing.row("c", "1", "base()", "x", [4.0, 8.0], against="ours()"), "pool": "all"},
        {**timing.row("c", "2", "ours()", "x", [1.0, 2.0]), "pool": "all"},
        {**timing.row("c", "1", "base()", "x", [6.0, 6.0], against="ours()"), "pool": "1"},
        {**timing.row("c", "1", "ours()", "x", [3.0, 3.0]), "pool": "1"},
        timing.row("c", "1", "alone()", "x", None, against="ours()", note="not timed"),
    ]
    out = timing.ratios(rows)
    assert (out[0]["ratio_min"], out[0]["ratio_median"]) == (4.0, 4.0)
    assert (out[2]["ratio_min"], out[2]["ratio_median"]) == (2.0, 2.0)
    assert out[1]["ratio_min"] is None and out[4]["ratio_min"] is None
    assert out[4]["rounds"] == 0 and out[4]["median"] is None


def test_print_rows_shows_threads_calls_and_both_statistics(capsys):
    rows = [
        {**timing.row("c", "1", "base()", "pairs", [4.0, 8.0], against="ours()"), "pool": "1"},
        {**timing.row("c", "1 (rayon)", "ours()", "CSR", [1.0, 2.0]), "pool": "1"},
    ]
    timing.print_rows(rows)
    lines = capsys.readouterr().out.strip().splitlines()
    assert "min s" in lines[0] and "median s" in lines[0] and "threads" in lines[0]
    assert "| c | 1 | 1 | `base()` | pairs | 4.000 | 6.000 | 2 | 4.00× / 4.00× |" in lines[2]
    assert "`ours()`" in lines[2] and "1 (rayon)" in lines[3]


def test_the_repeat_option_takes_one_round_or_more(capsys):
    import argparse

    parser = argparse.ArgumentParser()
    timing.add_repeat_option(parser, 3)
    assert parser.parse_args([]).repeat == 3 and parser.parse_args(["--repeat", "1"]).repeat == 1
    with pytest.raises(SystemExit):
        parser.parse_args(["--repeat", "0"])
    assert "must be at least 1, got 0" in capsys.readouterr().err
