"""The bench's cost model of bccmesh's core: over the cases of one run,

    core seconds ≈ a · tets + b · interface triangles

fitted by least squares (no constant term: an empty mesh costs nothing), where the core seconds
are ``mesher.generate``'s (refine, conform, smooth: the ``generate`` stage of the worker),
tets the core's output tets and interface triangles the triangles of its ``interface`` patch
(the object's surface, where conform and smoothing do their work). A tets/s figure alone makes a
surface-rich case (a scan, a fine porous volume, a sphere pack) look slow beside a smooth one of
the same size; a and b say what a tet and a surface triangle cost, the same for every case, and
the residual per case says where a case costs more or less than its counts explain.
"""
from __future__ import annotations

import math

import numpy as np

#: the fit needs at least this many cases, whose triangles-per-tet ratios differ
MIN_CASES = 2


def _counts(row: dict) -> tuple[float, float, float] | None:
    """(tets, interface triangles, core seconds) of an ok bccmesh row, else None."""
    if row.get("mesher") != "bccmesh" or row.get("status") != "ok":
        return None
    info = row.get("info") or {}
    tets = info.get("core_n_tets")
    tris = info.get("core_n_interface_triangles")
    seconds = (row.get("stages") or {}).get("generate")
    if not tets or tris is None or not seconds:
        return None
    return float(tets), float(tris), float(seconds)


def fit(rows: list[dict]) -> dict:
    """The fit over the bccmesh rows that have the counts; ``{"fitted": False, "why": ...}`` when
    they do not determine both costs (fewer than MIN_CASES cases, or all in one ratio)."""
    used = [(r["case"], c) for r in rows if (c := _counts(r)) is not None]
    out = {"model": "core seconds = a * tets + b * interface triangles", "n_cases": len(used)}
    if len(used) < MIN_CASES:
        return {**out, "fitted": False, "why": f"{len(used)} case(s) with counts; the fit needs "
                                               f"{MIN_CASES} or more"}
    x = np.array([[t, s] for _, (t, s, _) in used])
    y = np.array([sec for _, (_, _, sec) in used])
    # Relative residuals: weight each case by 1 / its time, so that a 0.05 s case counts as much
    # as a 10 s one (otherwise the largest case alone sets a and b).
    w = 1.0 / y
    coef, _, rank, _ = np.linalg.lstsq(x * w[:, None], y * w, rcond=None)
    if rank < 2:
        return {**out, "fitted": False, "why": "every case has the same triangles per tet: "
                                               "tets and triangles cannot be told apart"}
    a, b = (float(v) for v in coef)
    pred = x @ coef
    rms = 100.0 * float(np.sqrt(np.mean(((y - pred) * w) ** 2)))
    cases = []
    for (name, (t, s, sec)), p in zip(used, pred):
        cases.append({"case": name, "tets": int(t), "interface_triangles": int(s),
                      "triangles_per_tet": s / t, "core_s": sec, "model_s": float(p),
                      "residual_pct": 100.0 * (sec - p) / p if p > 0 else None,
                      "surface_share": (b * s) / p if p > 0 else None,
                      "core_tets_per_s": t / sec})
    caveats = []
    if len(used) == 2:
        caveats.append("two cases determine a and b exactly: no residual to judge the model by")
    if a <= 0 or b <= 0:
        caveats.append("a cost is not positive: these cases' times (on a shared machine, or too "
                       "few or too alike) do not determine both costs")
    return {**out, "fitted": True, "a_ns_per_tet": a * 1e9, "b_ns_per_triangle": b * 1e9,
            "caveats": caveats,
            "triangle_per_tet_cost": b / a if a else math.inf,
            "rms_residual_pct": rms, "cases": cases}


COLUMNS = [
    ("case", "case", "{}"),
    ("tets", "tets", "{:,}"),
    ("interface_triangles", "interface triangles", "{:,}"),
    ("triangles_per_tet", "triangles/tet", "{:.3f}"),
    ("core_s", "core s", "{:.3f}"),
    ("model_s", "model s", "{:.3f}"),
    ("residual_pct", "core − model %", "{:+.1f}"),
    ("surface_share", "surface share", "{:.0%}"),
    ("core_tets_per_s", "core tets/s", "{:,.0f}"),
]


def render(model: dict, table) -> list[str]:
    """The markdown lines of the cost model (``table(rows, COLUMNS)`` renders the rows)."""
    if not model:
        return []
    head = f"Cost model of the core: {model['model']}"
    if not model.get("fitted"):
        return [f"{head}: not fitted: {model['why']}.", ""]
    return [f"{head}, least squares over the {model['n_cases']} bccmesh cases of this run (each "
            f"weighted by 1 / its core seconds, no constant term): a = "
            f"{model['a_ns_per_tet']:.0f} ns per tet, b = {model['b_ns_per_triangle']:.0f} ns per "
            f"interface triangle (a triangle costs {model['triangle_per_tet_cost']:.1f} tets)"
            + f"; rms of (core − model) / core {model['rms_residual_pct']:.1f} %"
            + ". Surface share: the part of the model's time that b · triangles is."
            + "".join(f" Caveat: {c}." for c in model.get("caveats", [])), "",
            table(model["cases"], COLUMNS), ""]
