"""Run one mesher on one case in this process (started by bench/run.py, one process per run).

usage: worker.py MESHER CASE_JSON OUT_DIR [--threads N] [--no-write] [--write-max-tets N]

Writes OUT_DIR/result.json: seconds per stage and in total (input file to tetrahedra in memory,
writing excluded), resident memory and OS threads at start (after the mesher's modules are
imported), peak resident memory before the mesh is written, counts; and OUT_DIR/mesh.vtu for
meshcheck.py.
"""
from __future__ import annotations

import json
import resource
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def rss_now() -> int:
    """Current resident set size in bytes (Linux /proc)."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE")


def thread_count() -> int:
    """OS threads of this process now (Linux /proc)."""
    with open("/proc/self/status") as fh:
        return int(next(line for line in fh if line.startswith("Threads:")).split()[1])


def peak_rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def main(argv: list[str]) -> int:
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("mesher")
    ap.add_argument("case_json")
    ap.add_argument("out_dir")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--write-max-tets", type=float, default=float("inf"),
                    help="write mesh.vtu (for meshcheck) only up to this many tets")
    a = ap.parse_args(argv)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = {"mesher": a.mesher, "status": "error"}
    try:
        import numpy as np

        from bench.cases import Case
        from bench.meshers import RUNNERS, available, warm_up

        case = Case.from_json(json.loads(Path(a.case_json).read_text()))
        ok, why = available(a.mesher)
        if not ok:
            res.update(status=f"unavailable: {why}"[:160], error=why)
            return 0
        warm_up(a.mesher)
        threads0 = thread_count()  # helper threads the imports left (none with run.py's environment)
        rss0 = rss_now()
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        r = RUNNERS[a.mesher](case, a.threads)
        seconds = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        peak = peak_rss()
        tets = np.asarray(r.tets)
        res.update(status="ok", case=case.name, seconds=seconds, cpu_seconds=cpu, stages=r.stages, info=r.info,
                   n_tets=int(len(tets)), n_points=int(len(r.points)),
                   rss_start=rss0, peak_rss=peak, threads_at_start=threads0)
        if not a.no_write and 0 < len(tets) <= a.write_max_tets:
            import meshio

            t = time.perf_counter()
            m = meshio.Mesh(np.asarray(r.points, np.float64), [("tetra", tets.astype(np.int64))])
            meshio.write(out / "mesh.vtu", m, compression=None)
            res["write_seconds"] = time.perf_counter() - t
            res["mesh"] = str(out / "mesh.vtu")
    except BaseException as exc:  # reported in the table row
        res.update(status="error", error=f"{type(exc).__name__}: {exc}"[:500],
                   traceback=traceback.format_exc()[-3000:])
    finally:
        (out / "result.json").write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
