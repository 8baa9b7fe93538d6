#!/usr/bin/env python3
"""bccmesh side by side with TetGen, Gmsh, CGAL Mesh_3 and fTetWild, on the same inputs in the
same run, plus a size sweep of bccmesh alone (time and memory against mesh size).

    python bench/run.py                 # default cases (pack10k, berea128, fine96s16, fine96s10,
                                        # sphere, blob64), all meshers,
                                        # then a sweep of bccmesh to ~2 M tets (--max-tets)
    python bench/run.py --quick         # sphere + blob64, then a short sweep (to ~0.5 M tets)
    python bench/run.py --only bccmesh,tetgen --cases blob64
    python bench/run.py --full          # everything: + berea400, sweep up to ~100 M tets
    python bench/run.py --render bench/results/bench.json   # rewrite bench.md from the JSON

Each run is its own subprocess (bench/worker.py); its wall time and peak resident memory come
from the child's own rusage (os.wait4), its pipeline time from the worker's clock (input file
to tetrahedra in memory: writing excluded). The runs on a case go in rounds (every mesher once,
then the repeats in the same order: run_case). Every output mesh is measured by
tests/tools/meshcheck.py, the same ruler for all. Results: bench/results/bench.{json,md},
bench/results/scaling.{json,png}. See bench/README.md for the meaning of each column.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from bench import cases as _cases  # noqa: E402
from bench import cost_model  # noqa: E402
from bench.meshers import MESHERS, PEERS, applies, installed  # noqa: E402

MESHCHECK = HERE.parent / "tests" / "tools" / "meshcheck.py"
SWEEP_SIZES = (12, 16, 24, 32, 48, 64, 96, 128, 160, 200, 256, 320, 400, 500, 600)
QUICK_CASES = ("sphere", "blob64")

COLUMNS = [
    # key, header, format
    ("case", "case", "{}"),
    ("mesher", "mesher", "{}"),
    ("n_tets", "tets", "{:,}"),
    ("seconds", "s", "{:.2f}"),
    ("runs_s", "runs s", "runs"),
    ("tets_per_s", "tets/s", "{:,.0f}"),
    ("cpu_s", "CPU s", "{:.2f}"),
    ("peak_mib", "peak MiB", "{:,.0f}"),
    ("bytes_per_tet", "B/tet", "{:,.0f}"),
    ("q_mean", "q mean", "{:.3f}"),
    ("q_min", "q min", "{:.4f}"),
    ("dihedral_min_deg", "dih min °", "{:.2f}"),
    ("dihedral_max_deg", "dih max °", "{:.1f}"),
    ("volume_error_pct", "vol err %", "{:+.2f}"),
    ("invalid", "invalid", "{}"),
    ("speed_ratio", "tets/s bcc/peer", "{:.1f}×"),
    ("q_ratio", "q mean bcc/peer", "{:.2f}"),
    ("load_1min", "load", "{:.1f}"),
    ("status", "status", "{}"),
]
RATIO_COLUMNS = [
    ("case", "case", "{}"),
    ("peer", "peer", "{}"),
    ("speed", "tets/s bcc/peer", "{:.1f}×"),
    ("memory", "B/tet bcc/peer", "{:.2f}"),
    ("q_ratio", "q mean bcc/peer", "{:.2f}"),
    ("q_mean", "q mean bcc − peer", "{:+.3f}"),
    ("q_min_ratio", "q min bcc/peer", "{:.3g}"),
    ("dihedral_min", "dih min bcc − peer °", "{:+.2f}"),
    ("volume_error", "|vol err| bcc − peer %", "{:+.2f}"),
]


# ------------------------------------------------------------------------------------------
# one run


def _limit_memory(gib: float):
    def f():
        os.setsid()
        if gib > 0:
            lim = int(gib * 2 ** 30)
            resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
    return f


# The workers' environment. No mesher here uses BLAS, but numpy's and scipy's OpenBLAS each start a
# thread pool when imported, and its threads spin for about 0.1 s before they sleep: the imports
# come just before the clock starts, so without this a pool thread held one of the cores through
# the first 0.1 s of every timed run (a whole run on the small cases).
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1"}


def run_one(mesher: str, case: _cases.Case, work: Path, args) -> dict:
    """Run ``mesher`` on ``case`` in a fresh process, then meshcheck its mesh. One table row."""
    d = work / f"{case.name}.{mesher}"
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    case_json = d / "case.json"
    case_json.write_text(json.dumps(case.to_json()))
    cmd = [sys.executable, str(HERE / "worker.py"), mesher, str(case_json), str(d),
           "--threads", str(args.threads), "--write-max-tets", str(args.check_max_tets)]
    row = {"case": case.name, "mesher": mesher, "status": "error", "case_path": case.path,
           "ref_volume": case.ref_volume, "load_at_start": os.getloadavg()}
    row["load_1min"] = row["load_at_start"][0]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=open(d / "stdout.txt", "wb"), stderr=open(d / "stderr.txt", "wb"),
                         preexec_fn=_limit_memory(args.mem_limit_gib),
                         cwd=str(d),  # scratch files of a peer stay in its run folder
                         env={**os.environ, **WORKER_ENV})
    status, ru, timed_out = None, None, False
    while True:
        pid, st, r = os.wait4(p.pid, os.WNOHANG)
        if pid:
            status, ru = st, r
            break
        if time.perf_counter() - t0 > args.timeout:
            timed_out = True
            os.killpg(p.pid, signal.SIGKILL)
            _, status, ru = os.wait4(p.pid, 0)
            break
        time.sleep(0.02)
    p.returncode = os.waitstatus_to_exitcode(status)
    row["wall_s"] = time.perf_counter() - t0
    row["child_peak_rss"] = ru.ru_maxrss * 1024
    row["child_cpu_s"] = ru.ru_utime + ru.ru_stime
    res_path = d / "result.json"
    res = json.loads(res_path.read_text()) if res_path.exists() else {}
    if timed_out:
        row.update(status=f"timeout > {args.timeout:.0f} s")
        return row
    if not res:
        err = (d / "stderr.txt").read_text(errors="replace")[-300:]
        row.update(status=f"crashed (exit {p.returncode})", error=err)
        return row
    row["status"] = res["status"]
    if res["status"] != "ok":
        row["error"] = res.get("error", "")
        if res.get("traceback"):
            row["traceback"] = res["traceback"]
        return row
    n = res["n_tets"]
    row.update(n_tets=n, n_points=res["n_points"], seconds=res["seconds"], stages=res["stages"],
               cpu_s=res.get("cpu_seconds"),
               info=res.get("info", {}), rss_start=res["rss_start"], peak_rss=res["peak_rss"],
               threads_at_start=res.get("threads_at_start"), write_s=res.get("write_seconds"))
    row["tets_per_s"] = n / res["seconds"] if res["seconds"] > 0 else None
    row["peak_mib"] = res["peak_rss"] / 2 ** 20
    row["bytes_per_tet"] = (res["peak_rss"] - res["rss_start"]) / n if n else None
    if res.get("mesh") and n <= args.check_max_tets:
        check = meshcheck(res["mesh"], args)
        if check.get("timed_out"):  # the mesh is there, the ruler was too slow: as for a big mesh
            check = {"skipped": check["error"]}
        row["check"] = check
        if "error" in check:
            row["status"] = "meshcheck failed"
        elif "skipped" not in check:
            row.update({k: check[k] for k in ("q_mean", "q_min", "dihedral_min_deg", "dihedral_max_deg",
                                              "volume", "inverted", "zero_volume", "nonmanifold_faces",
                                              "open_boundary_edges")})
            row["volume_error_pct"] = 100.0 * (check["volume"] - case.ref_volume) / case.ref_volume
            row["invalid"] = (check["inverted"] + check["zero_volume"] + check["nonmanifold_faces"]
                              + check["open_boundary_edges"])
    elif n > args.check_max_tets:
        row["check"] = {"skipped": f"more than {args.check_max_tets:,} tets"}
    if "skipped" in row.get("check", {}):  # unmeasured by meshcheck: bccmesh's own mean q
        q = res.get("info", {}).get("stats_q_mean")
        if q is not None:
            row["q_mean_own_stats"] = q
    if not args.keep_meshes and res.get("mesh"):
        Path(res["mesh"]).unlink(missing_ok=True)
    return row


def wants_another_run(runs: list[dict], args) -> bool:
    """Whether a mesher's runs on a case go on: up to --repeat runs while its first run succeeded
    in less than --repeat-below seconds (the same rule for every mesher)."""
    if not runs:
        return True
    first = runs[0]
    return (len(runs) < args.repeat and first.get("status") == "ok" and first.get("seconds") is not None
            and first["seconds"] < args.repeat_below)


def best_of(runs: list[dict]) -> dict:
    """The row of the fastest successful run, with the seconds of all runs. One run on a shared
    machine can be slowed by a third; the fastest of a few is the closest to what the mesher
    costs."""
    ok = [r for r in runs if r.get("status") == "ok" and r.get("seconds") is not None]
    best = dict(min(ok, key=lambda r: r["seconds"]) if ok else runs[0])
    best["runs_s"] = [r.get("seconds") for r in runs]
    return best


def run_case(meshers: list[str], case: _cases.Case, work: Path, args, run=None, on_run=None) -> dict:
    """The meshers' runs on one case in rounds: each mesher once, then again in the same order
    for those that want another run (wants_another_run). So the repeats of bccmesh and of each
    peer are spread over the same minutes, and a slow stretch of a shared machine falls on all
    of them alike, not on one mesher's three runs. Returns mesher -> best_of its runs; on_run
    is called with that dict after every run."""
    run = run or run_one
    runs: dict[str, list[dict]] = {m: [] for m in meshers}
    while True:
        due = [m for m in meshers if wants_another_run(runs[m], args)]
        if not due:
            return {m: best_of(rs) for m, rs in runs.items()}
        for m in due:
            runs[m].append(run(m, case, work, args))
            if on_run:
                on_run(m, {k: best_of(rs) for k, rs in runs.items() if rs})


def meshcheck(mesh_path: str, args) -> dict:
    t = time.perf_counter()
    try:
        out = subprocess.run([sys.executable, str(MESHCHECK), mesh_path, "--json"], capture_output=True,
                             text=True, timeout=args.timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"meshcheck took more than {args.timeout:.0f} s", "timed_out": True}
    if out.returncode != 0:
        return {"error": out.stderr[-500:]}
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["seconds"] = time.perf_counter() - t
    return r


# ------------------------------------------------------------------------------------------
# tables


def fmt(v, f):
    if v is None or v == "":
        return "–"
    if f == "runs":  # the seconds of each run of a row: "0.25, 0.27, 0.31"
        return ", ".join(fmt(x, "{:.2f}") for x in v) if isinstance(v, list) and len(v) > 1 else "–"
    try:
        return f.format(v)
    except (ValueError, TypeError):
        return str(v)


def markdown_table(rows: list[dict], columns) -> str:
    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(fmt(r.get(k), f) for k, _, f in columns) + " |" for r in rows]
    return "\n".join([head, sep] + body)


def ratios(rows: list[dict]) -> list[dict]:
    """bccmesh / peer on each case, from rows of the same run."""
    out = []
    by_case: dict[str, dict[str, dict]] = {}
    for r in rows:
        by_case.setdefault(r["case"], {})[r["mesher"]] = r
    for case, rs in by_case.items():
        b = rs.get("bccmesh")
        if not b or b.get("status") != "ok":
            continue
        for peer in PEERS:
            p = rs.get(peer)
            if not p or p.get("status") != "ok":
                continue
            q = {"case": case, "peer": peer}

            def ratio(k):
                return b[k] / p[k] if b.get(k) and p.get(k) else None

            def diff(k):
                return b[k] - p[k] if b.get(k) is not None and p.get(k) is not None else None

            q["speed"] = ratio("tets_per_s")
            q["memory"] = ratio("bytes_per_tet")
            q["q_ratio"] = ratio("q_mean")
            q["q_min_ratio"] = ratio("q_min")
            q["q_mean"] = diff("q_mean")
            q["dihedral_min"] = diff("dihedral_min_deg")
            if b.get("volume_error_pct") is not None and p.get("volume_error_pct") is not None:
                q["volume_error"] = abs(b["volume_error_pct"]) - abs(p["volume_error_pct"])
            # the same numbers on the peer's own row of the main table
            p["speed_ratio"], p["q_ratio"] = q["speed"], q["q_ratio"]
            out.append(q)
    return out


def machine() -> dict:
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return {"cores": os.cpu_count(), "memory_gib": round(mem / 2 ** 30, 1), "cpu": cpu,
            "python": platform.python_version(), "load_average_at_start": os.getloadavg()}


def versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("bccmesh", "tetgen", "gmsh", "pygalmesh", "wildmeshing", "scikit-image", "numpy"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


# ------------------------------------------------------------------------------------------
# size sweep (bccmesh alone)


def case_key(case: _cases.Case) -> str:
    """Same input file and options: the same run (the sweep reuses a main-table row of it)."""
    return json.dumps([case.path, case.options], sort_keys=True)


def sweep(work: Path, args, log, rows: list[dict], save, done: dict | None = None) -> list[dict]:
    """bccmesh alone on blob n^3 for growing n, appending to ``rows`` (saved after each run), up
    to --max-tets (estimated from the last size before a run is started). ``done``: bccmesh rows
    of this run by case_key, reused rather than run twice (e.g. blob64 of the main table)."""
    done = done or {}
    last = None
    for n in SWEEP_SIZES:
        if n > args.sweep_max_n:
            break
        if last is not None:
            est = last["n_tets"] * (n / last["n"]) ** 3
            if est > args.max_tets:
                log(f"sweep: stop before blob{n} (about {est:,.0f} tets > --max-tets {args.max_tets:,})")
                break
        case = _cases.make_case(f"blob{n}", args.cache)
        prev = done.get(case_key(case))
        if prev is not None and prev.get("status") == "ok":
            r = dict(prev, same_run_as=f"{prev['case']} in the main table")
        else:
            r = run_one("bccmesh", case, work, args)
        r["n"] = n
        r["case"] = f"blob{n}"
        rows.append(r)
        save()
        log(f"sweep blob{n}: {r.get('n_tets', 0):,} tets, {fmt(r.get('seconds'), '{:.2f}')} s, "
            f"{fmt(r.get('peak_mib'), '{:.0f}')} MiB, {r['status']}")
        if r["status"] != "ok" or not r.get("n_tets"):
            break
        last = r
    return rows


def plot(rows: list[dict], path: Path) -> bool:
    pts = [r for r in rows if r.get("status") == "ok" and r.get("n_tets")]
    if not pts:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = np.array([r["n_tets"] for r in pts], float)
    s = np.array([r["seconds"] for r in pts], float)
    m = np.array([r["peak_rss"] for r in pts], float) / 2 ** 20
    net = np.array([r["peak_rss"] - r["rss_start"] for r in pts], float) / 2 ** 20
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].loglog(n, s, "o-", label="bccmesh (read + mesh + stats)")
    ref = np.geomspace(max(n.min(), 1e3), max(n.max(), 1e6), 20)
    ax[0].loglog(ref, ref / 1e6, "k--", lw=0.8, label="1 M tets/s target")
    ax[0].set_xlabel("tetrahedra")
    ax[0].set_ylabel("seconds")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[0].legend()
    ax[1].loglog(n, m, "o-", label="peak RSS")
    ax[1].loglog(n, np.maximum(net, 1e-3), "s-", label="peak RSS − start RSS")
    ax[1].loglog(ref, ref * 150 / 2 ** 20, "k--", lw=0.8, label="150 B/tet target")
    ax[1].set_xlabel("tetrahedra")
    ax[1].set_ylabel("MiB")
    ax[1].grid(True, which="both", alpha=0.3)
    ax[1].legend()
    fig.suptitle("bccmesh on periodic blob volumes (porosity 0.7, edge 2 voxels), "
                 f"{os.cpu_count()} cores, {_dt.date.today().isoformat()}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# ------------------------------------------------------------------------------------------
# results


def command_line(argv) -> str:
    """The command as it was typed, as far as this process can tell (niceness included)."""
    try:
        nice = os.getpriority(os.PRIO_PROCESS, 0)
    except OSError:
        nice = 0
    py = sys.executable
    try:
        py = os.path.relpath(py, HERE.parent) if Path(py).is_relative_to(HERE.parent) else py
    except ValueError:
        pass
    run = os.path.relpath(HERE / "run.py", Path.cwd()) if Path.cwd() == HERE.parent else str(HERE / "run.py")
    cmd = " ".join([py, run] + [shlex.quote(x) for x in argv])
    return (f"nice -n {nice} " if nice else "") + cmd


def write_results(args, rows, sweep_rows, case_names, cmd, started, load0, final=False) -> str:
    """bench.json and bench.md (and scaling.json / scaling.png) from the rows so far; called
    after every run, so that an interrupted benchmark leaves what it measured."""
    rat = ratios(rows)
    finished = _dt.datetime.now(_dt.timezone.utc)
    mach = machine()
    mach["load_average_at_start"] = load0
    doc = {"started": started.isoformat(timespec="seconds"), "finished": finished.isoformat(timespec="seconds"),
           "complete": final, "command": cmd, "machine": mach, "versions": versions(),
           "settings": {"timeout_s": args.timeout, "mem_limit_gib": args.mem_limit_gib,
                        "threads": args.threads, "max_tets": args.max_tets,
                        "max_case_tets": args.max_case_tets, "repeat": args.repeat,
                        "repeat_below_s": args.repeat_below, "worker_env": WORKER_ENV},
           "columns": [k for k, _, _ in COLUMNS], "rows": rows, "ratios": rat, "sweep": sweep_rows,
           "cost_model": cost_model.fit(rows),
           "cases": {c: _cases.make_case(c, args.cache).note for c in case_names}}
    stem = args.out / "bench"
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float))
    if sweep_rows:
        (args.out / "scaling.json").write_text(json.dumps(
            {"command": cmd, "machine": mach, "started": doc["started"], "rows": sweep_rows},
            indent=1, default=float))
    has_plot = bool(final and sweep_rows and plot(sweep_rows, args.out / "scaling.png"))
    text = render(doc, has_plot)
    stem.with_suffix(".md").write_text(text)
    return text


def render(doc: dict, has_plot: bool = False) -> str:
    """bench.md from the bench.json document (also: ``run.py --render bench.json``)."""
    started = _dt.datetime.fromisoformat(doc["started"])
    finished = _dt.datetime.fromisoformat(doc["finished"])
    mach, cmd = doc["machine"], doc["command"]
    la = ", ".join(f"{x:.2f}" for x in mach["load_average_at_start"])
    md = [f"Measured {started:%Y-%m-%d %H:%M} – {finished:%H:%M} UTC{'' if doc['complete'] else ' (incomplete)'} "
          f"with `{cmd}` on {mach['cpu']}, {mach['cores']} cores, {mach['memory_gib']} GiB; "
          f"load average at start {la} (1, 5, 15 min; the machine is shared, see the load column); "
          f"timeout {doc['settings']['timeout_s']:.0f} s per run"
          + (f"; a run under {doc['settings']['repeat_below_s']:.0f} s is repeated, up to "
             f"{doc['settings']['repeat']} runs, and the fastest reported (runs s: all of them)"
             if doc["settings"].get("repeat", 1) > 1 and doc["rows"] else "")
          + "".join(f"; workers run with `{k}={v}`" for k, v in doc["settings"].get("worker_env", {}).items())
          + ".", ""]
    if doc["rows"]:
        md += [markdown_table(doc["rows"], COLUMNS), ""]
    if doc["ratios"]:
        md += ["bccmesh / peer, same run:", "", markdown_table(doc["ratios"], RATIO_COLUMNS), ""]
    md += cost_model.render(doc.get("cost_model"), markdown_table)
    if doc["sweep"]:
        md += ["Size sweep, bccmesh alone (periodic blob n³, porosity 0.7, edge 2 voxels; one run per "
               "size, the main table's row where it has the same case):", "",
               markdown_table(doc["sweep"], COLUMNS), ""]
        if has_plot:
            md += ["![time and memory against mesh size](scaling.png)", ""]
    return "\n".join(md)


# ------------------------------------------------------------------------------------------


def parse(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small cases only (sphere, blob64), short sweep")
    ap.add_argument("--full", action="store_true",
                    help="all cases (+ berea400) and the sweep up to 100 M tets (on the machine alone)")
    ap.add_argument("--cases", default=None, help="comma-separated case names (" + ", ".join(_cases.CASES) + ")")
    ap.add_argument("--only", action="append", default=[],
                    help="run only these meshers and/or cases (comma-separated names; repeatable)")
    ap.add_argument("--max-tets", type=float, default=None,
                    help="upper end of the size sweep (default 2e6, --quick 5e5, --full 1.1e8)")
    ap.add_argument("--max-case-tets", type=float, default=None,
                    help="skip a case whose estimated size is larger (berea400, estimated from berea128; "
                         "default 2e7, --full 2e8)")
    ap.add_argument("--no-sweep", action="store_true", help="skip the bccmesh size sweep")
    ap.add_argument("--sweep-only", action="store_true", help="only the size sweep")
    ap.add_argument("--sweep-max-n", type=int, default=600, help="largest blob edge in the sweep")
    ap.add_argument("--threads", type=int, default=0, help="threads for bccmesh and Gmsh (0 = all)")
    ap.add_argument("--timeout", type=float, default=300,
                    help="seconds per run before it is killed (the row then says timeout)")
    ap.add_argument("--mem-limit-gib", type=float, default=22.0, help="address-space limit per run")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of a mesher on a case, each in a fresh process, while one takes less than "
                         "--repeat-below seconds; the fastest is reported (1: one run each)")
    ap.add_argument("--repeat-below", type=float, default=20.0, help="see --repeat")
    ap.add_argument("--check-max-tets", type=float, default=8e6,
                    help="meshcheck meshes up to this size (larger ones: bccmesh's own q only)")
    ap.add_argument("--keep-meshes", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--cache", type=Path, default=_cases.DEFAULT_CACHE)
    ap.add_argument("--work", type=Path, default=None, help="folder for the meshes (default: a temp dir)")
    a = ap.parse_args(argv)
    a.only = [x for o in a.only for x in o.split(",") if x]
    if a.max_tets is None:
        a.max_tets = 5e5 if a.quick else (1.1e8 if a.full else 2e6)
    if a.max_case_tets is None:
        a.max_case_tets = 2e8 if a.full else 2e7
    return a


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--render"]:  # rewrite bench.md from a bench.json, measuring nothing
        src = Path(argv[1])
        doc = json.loads(src.read_text())
        doc["ratios"] = ratios(doc["rows"])
        doc["cost_model"] = cost_model.fit(doc["rows"])
        png = (src.parent / "scaling.png").exists()
        src.with_suffix(".md").write_text(render(doc, png and bool(doc["sweep"])))
        return 0
    args = parse(argv)
    started = _dt.datetime.now(_dt.timezone.utc)

    def log(msg):
        print(f"[{_dt.datetime.now():%H:%M:%S}] {msg}", flush=True)

    only_meshers = [o for o in args.only if o in MESHERS]
    only_cases = [o for o in args.only if o not in MESHERS]
    unknown = [o for o in only_cases if o not in _cases.CASES and o != "tiny" and not o.startswith("blob")
               and not _cases.fine_name(o)]
    if unknown:
        print(f"bench: unknown name(s) in --only: {', '.join(unknown)} "
              f"(meshers: {', '.join(MESHERS)}; cases: {', '.join(_cases.CASES)})", file=sys.stderr)
        return 2
    if args.cases:
        case_names = [c for c in args.cases.split(",") if c]
    elif only_cases:
        case_names = only_cases
    elif args.quick:
        case_names = list(QUICK_CASES)
    elif args.full:
        case_names = list(_cases.CASES)
    else:
        case_names = [c for c, default in _cases.CASES.items() if default]
    meshers = only_meshers or list(MESHERS)
    if args.sweep_only:
        case_names = []

    args.out.mkdir(parents=True, exist_ok=True)
    work = args.work or Path(tempfile.mkdtemp(prefix="bccbench-"))
    work.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    sweep_rows: list[dict] = []
    cmd = command_line(argv)
    load0 = os.getloadavg()
    done: dict[str, dict] = {}

    def save(final: bool = False) -> str:
        return write_results(args, rows, sweep_rows, case_names, cmd, started, load0, final)

    for cname in case_names:
        log(f"case {cname}: preparing")
        case = _cases.make_case(cname, args.cache)
        too_big = ""
        small = done.get(case_key(_cases.make_case(case.estimate_from, args.cache))) if case.estimate_from else None
        if small and small.get("n_tets"):
            est = small["n_tets"] * case.estimate_factor
            if est > args.max_case_tets:
                too_big = (f"skipped: about {est / 1e6:,.0f} M tets ({case.estimate_from} × "
                           f"{case.estimate_factor:.1f}) > --max-case-tets {args.max_case_tets:.3g}")
        status = {}  # why a mesher does not run on this case
        for m in meshers:
            ok, why = installed(m)
            if too_big:
                ok, why = False, too_big
            elif ok:
                ok, why = applies(m, case)
                why = "" if ok else f"skipped: {why}"
            if not ok:
                status[m] = why
                log(f"case {cname}: {m}: {why}")
        runners = [m for m in meshers if m not in status]
        before = len(rows)

        def case_rows(best: dict) -> None:  # this case's rows, in mesher order, as they stand
            del rows[before:]
            rows.extend(best[m] if m in best else {"case": cname, "mesher": m, "status": status[m]}
                        for m in meshers if m in best or m in status)

        def on_run(m: str, best: dict) -> None:
            r = best[m]
            case_rows(best)
            save()
            log(f"case {cname}: {m} (best of {len(r['runs_s'])}): {r['status']}, {r.get('n_tets', 0):,} tets, "
                f"{fmt(r.get('seconds'), '{:.2f}')} s, {fmt(r.get('tets_per_s'), '{:,.0f}')} tets/s, "
                f"q mean {fmt(r.get('q_mean'), '{:.3f}')}, dih min {fmt(r.get('dihedral_min_deg'), '{:.2f}')}"
                + (f" [{r.get('error', '')[:160]}]" if r.get("error") else ""))

        case_rows({})
        if runners:
            log(f"case {cname}: {', '.join(runners)} in rounds ...")
            best = run_case(runners, case, work, args, on_run=on_run)  # rows saved after each run
            if "bccmesh" in best:
                done[case_key(case)] = best["bccmesh"]
    do_sweep = (not args.no_sweep) and (not only_meshers or "bccmesh" in only_meshers) and \
        (not only_cases or args.sweep_only)
    if do_sweep:
        sweep(work, args, log, sweep_rows, save, done)
    md = save(final=True)
    print(md)
    log(f"wrote {args.out / 'bench'}.json, .md")
    if args.work is None and not args.keep_meshes:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
