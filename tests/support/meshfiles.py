"""Reading written mesh files with the outside rulers: Gmsh itself (physical groups by name with
their element counts) and tests/tools/meshcheck.py (the figures our statistics must equal)."""
from __future__ import annotations

import importlib.util
import signal

import pytest

from tests.support.procs import ROOT

MESHCHECK = ROOT / "tests" / "tools" / "meshcheck.py"

#: statistics JSON key path -> meshcheck.py report key, for the figures both compute
STATS_VS_MESHCHECK = {
    ("n_tets",): "n_tets", ("n_nodes",): "n_points", ("volume",): "volume",
    ("quality", "min"): "q_min", ("quality", "mean"): "q_mean",
    ("quality", "median"): "q_median", ("quality", "p01"): "q_p01",
    ("dihedral_deg", "min"): "dihedral_min_deg", ("dihedral_deg", "max"): "dihedral_max_deg",
    ("diameter", "min"): "diameter_min", ("diameter", "mean"): "diameter_mean",
    ("diameter", "max"): "diameter_max"}


def load_meshcheck():
    """The shared ruler as a module (its check(points, tets) and tet_metrics)."""
    spec = importlib.util.spec_from_file_location("meshcheck", MESHCHECK)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def assert_stats_equal_meshcheck(stats: dict, report: dict, rel: float = 1e-9) -> None:
    for keys, mk in STATS_VS_MESHCHECK.items():
        v = stats
        for k in keys:
            v = v[k]
        assert v == pytest.approx(report[mk], rel=rel, abs=1e-12), (keys, v, report[mk])
    assert stats["validity"]["inverted"] == report["inverted"] == 0
    assert stats["validity"]["zero_volume"] == report["zero_volume"] == 0


def gmsh_physical_groups(path) -> tuple[dict[tuple[int, str], int], object, object]:
    """Open PATH in Gmsh: {(dim, physical name): element count}, node tags, node coordinates."""
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    # Gmsh's initialize sets SIGPIPE back to its default action (end the process); Python
    # ignores it, so that a write to a closed socket raises instead. Without this, a later test
    # whose server hangs up mid-request would end the whole test run without a word.
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        found = {}
        for dim, tag in gmsh.model.getPhysicalGroups():
            n = sum(len(t) for e in gmsh.model.getEntitiesForPhysicalGroup(dim, tag)
                    for t in gmsh.model.mesh.getElements(dim, e)[1])
            found[(dim, gmsh.model.getPhysicalName(dim, tag))] = n
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
    finally:
        gmsh.finalize()
    return found, node_tags, coords
