# prof.py CASE [REPS] [THREADS]: stage timings of bccmesh on a bench case, best over REPS
import sys, time
from pathlib import Path
from bench.cases import _build
from bench.meshers import run_bccmesh, warm_up
case, reps, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
c = _build(case, Path("bench/.cache")); warm_up("bccmesh"); best = {}
for r in range(reps):
    t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
    res = run_bccmesh(c, threads)
    tim = dict(res.info["core_timings_s"]); tim.update(res.stages)
    tim["WALL"], tim["CPU"], tim["MAIN"] = time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - m0
    for k, v in tim.items(): best[k] = min(best.get(k, 1e9), v)
for k in sorted(best): print(f"{k:18s} {best[k] * 1000:9.1f} ms")
