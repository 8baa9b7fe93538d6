"""Pass 1 shifting (paper §3.3.1): a node is shifted onto the surface only when no incident tet
falls below ``shift_quality``, or below half of it when splitting would leave the node's tets more
than twice as bad (counted as ``nodes_shifted_over_split``). Shown on the output alone: with
``material both`` every template node inside the box survives, at its lattice position or shifted
along one of its edges; a node off the lattice lying on a template edge one end of which is gone
from the lattice is that end, shifted (a crossing point of pass 2 lies on an edge whose ends both
stayed). Tets whose nodes map back to a template tet were not split; those that touch a shifted
node keep q >= shift_quality, or >= shift_quality / 2 around the nodes shifted over a split."""
from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mesher import _core, _core_testing
from mesher.domain import CsgDomain
from mesher.errors import InputError

from meshcheck_helpers import bcc_template, check_mesh, tet_quality

UNIT = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
SPHERE = {"box": {"min": UNIT[0], "max": UNIT[1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
A = 0.0625


@pytest.fixture(scope="module")
def template():
    p, t, nb = bcc_template(*UNIT, A)
    edges = {tuple(sorted(e)) for i, j in itertools.combinations(range(4), 2)
             for e in zip(t[:, i].tolist(), t[:, j].tolist())}
    return p, t, nb, {tuple(sorted(x)) for x in t.tolist()}, edges


def unsplit_tets_at_shifted_nodes(m, template):
    """Mask of the output tets that are template tets with at least one shifted node, away
    from the box faces (box clipping drops nodes too, which would blur the mapping)."""
    p, _, _, tets, edges = template
    P, T = m["points"], m["tets"]
    tree = cKDTree(p)
    d, idx = tree.query(P)
    on_lattice = d < 1e-12
    present = np.zeros(len(p), bool)
    present[idx[on_lattice]] = True
    orig = np.where(on_lattice, idx, -1)
    for k in np.flatnonzero(~on_lattice):
        ends = set()
        for u, v in itertools.combinations(tree.query_ball_point(P[k], A * (1 + 1e-6)), 2):
            if tuple(sorted((u, v))) not in edges:
                continue
            w = p[v] - p[u]
            s = np.dot(P[k] - p[u], w) / np.dot(w, w)
            if 0 <= s <= 1 and np.linalg.norm(p[u] + s * w - P[k]) < 1e-9:
                ends.update((u, v))
        gone = [u for u in ends if not present[u]]
        if len(gone) == 1:
            orig[k] = gone[0]
    o = orig[T]
    template_tet = np.array([(row >= 0).all() and tuple(sorted(row)) in tets for row in o])
    inner = np.all((P[T] > 1e-9) & (P[T] < 1 - 1e-9), axis=(1, 2))
    return template_tet & ~on_lattice[T].all(axis=1) & inner


@pytest.mark.parametrize("limit,next_limit", [(0.2, 0.5), (0.5, 0.7), (0.7, 0.85)])
def test_no_shift_leaves_a_tet_below_shift_quality(template, limit, next_limit):
    p, t, nb = template[:3]
    dom = CsgDomain(SPHERE)
    m = _core_testing.conform_template(p, t, nb, dom.indicator(), *UNIT,
                                {"smooth_iterations": 0, "shift_quality": limit, "material": "both"})
    check_mesh(m, dom.indicator(), UNIT)
    sel = unsplit_tets_at_shifted_nodes(m, template)
    assert sel.sum() > 500  # shifted nodes in unsplit tets: the check has something to check
    q = tet_quality(m["points"], m["tets"][sel])
    over = m["info"]["nodes_shifted_over_split"]
    assert q.min() >= limit / 2
    # below the limit only around nodes shifted over a split (24 tets at a BCC node)
    assert (q < limit).sum() <= 24 * over
    # and the limit binds: some shifts made tets that the next, stricter limit would refuse
    assert q.min() < next_limit


def test_shift_quality_must_be_positive(tmp_path):
    """q = 0 is a flat or inverted tet: a limit of 0 lets a shift make one (the core's test is
    q >= shift_quality), so the option starts above 0 in every entry point."""
    from mesher.api import generate
    from mesher.options import MeshOptions

    with pytest.raises(ValueError, match="shift_quality"):
        MeshOptions(shift_quality=0)
    with pytest.raises(InputError, match="shift_quality"):
        generate(CsgDomain(SPHERE), {"shift_quality": 0.0})
    spec = tmp_path / "sphere.json"
    import json
    spec.write_text(json.dumps(SPHERE))
    r = subprocess.run([sys.executable, "-m", "mesher.cli", "mesh", str(spec), "-o",
                        str(tmp_path / "o.msh"), "--shift-quality", "0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "shift" in r.stderr and "Traceback" not in r.stderr
    assert MeshOptions(shift_quality=1e-3).shift_quality == 1e-3
    # the core refuses it too, for callers that bypass the options model
    p, t, nb = bcc_template(*UNIT, 0.25)
    with pytest.raises(_core.CoreInputError, match="shift_quality"):
        _core_testing.conform_template(p, t, nb, CsgDomain(SPHERE).indicator(), *UNIT,
                                {"shift_quality": 0.0})
