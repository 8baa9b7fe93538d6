"""The order of the benchmark's runs on one case (bench/run.py run_case): every mesher once, then
the repeats in rounds, so that bccmesh's runs and each peer's fall in the same minutes of a shared
machine. The runs here are stand-ins that return a given time: only the schedule is tested."""
from __future__ import annotations

from types import SimpleNamespace

from bench.run import best_of, run_case

ARGS = SimpleNamespace(repeat=3, repeat_below=20.0)


def schedule(seconds: dict[str, list]):
    """run_case over stand-in runs: mesher -> the seconds of its successive runs (None: failed)."""
    order, left = [], {m: list(s) for m, s in seconds.items()}

    def run(m, case, work, args):
        order.append(m)
        s = left[m].pop(0)
        return {"mesher": m, "status": "ok" if s is not None else "timeout > 120 s", "seconds": s}

    best = run_case(list(seconds), None, None, ARGS, run=run)
    return order, best


def test_repeats_come_in_rounds():
    order, best = schedule({"bccmesh": [0.05, 0.04, 0.06], "tetgen": [5.0, 4.0, 6.0], "gmsh": [2.0, 1.5, 2.5]})
    assert order == ["bccmesh", "tetgen", "gmsh"] * 3
    assert best["bccmesh"]["seconds"] == 0.04 and best["bccmesh"]["runs_s"] == [0.05, 0.04, 0.06]
    assert best["tetgen"]["seconds"] == 4.0 and best["gmsh"]["seconds"] == 1.5


def test_slow_or_failed_runs_are_not_repeated():
    # a first run of 20 s or more, or one that failed, is the mesher's only run; the others go on
    order, best = schedule({"bccmesh": [0.3, 0.2, 0.25], "gmsh": [98.0], "cgal": [None]})
    assert order == ["bccmesh", "gmsh", "cgal", "bccmesh", "bccmesh"]
    assert best["gmsh"]["runs_s"] == [98.0] and best["cgal"]["status"].startswith("timeout")
    assert best["bccmesh"]["seconds"] == 0.2


def test_the_fastest_successful_run_is_reported():
    row = best_of([{"status": "ok", "seconds": 3.0}, {"status": "crashed (exit -9)", "seconds": None},
                   {"status": "ok", "seconds": 2.5}])
    assert row["seconds"] == 2.5 and row["runs_s"] == [3.0, None, 2.5]
