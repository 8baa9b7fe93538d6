"""checkMesh on the pore space of every real scan of the test data (tests/data/ct), as a CFD
user would mesh it: pore phase, keep_largest, default options and ``--h-min 2``, written by our
foam writer. Asserted: "Mesh OK" with no failed check, one region, non-orthogonality under 70°.
Where checkMesh does not say so today, the case is an expected failure (strict) carrying the
measured reason, so that it turns into a pass (and an alarm to remove the mark) when the core's
meshes improve."""
from __future__ import annotations

import pytest

import mesher
from mesher.io import load_domain
from mesher.io.writers import write_mesh

from .support import check_mesh, need_openfoam

#: scan -> its inside rule for the pore space; a centre crop of 64³ voxels keeps each run to
#: seconds (the whole 128³ scans give 4 M tets, about a minute each in checkMesh alone)
SCANS = {
    "berea_128.tif": {"threshold": 127, "phase": "below"},
    "ketton_128x128x128_uint8.raw": {"threshold": 127, "phase": "below", "shape": [128, 128, 128],
                                     "dtype": "uint8"},
    "fiberform_100.tif": {"threshold": "otsu", "phase": "below"},
    "soil_100x128x128.npy": {"threshold": "otsu", "phase": "below"},
}
CROP = {"berea_128.tif": [32, 96, 32, 96, 32, 96],
        "ketton_128x128x128_uint8.raw": [32, 96, 32, 96, 32, 96],
        "fiberform_100.tif": [18, 82, 18, 82, 18, 82],
        "soil_100x128x128.npy": [18, 82, 32, 96, 32, 96]}
SIZINGS = {"default": {}, "h_min_2": {"h_min": 2}}
#: what checkMesh says on these meshes where it does not pass (cases not listed pass): "Mesh
#: OK", one region (keep_largest leaves one piece of the mesh since the core's pinch repair and
#: the pieces pass), but one Berea face steeper than 70° (the Ketton crop's was, at 76.3°; it
#: is 59.5° now); the core's quality near such pinches decides it
KNOWN = {
    ("berea_128.tif", "default"): "Mesh OK, 1 region, but non-orthogonality max 72.5° (over "
                                  "70°)",
}


@pytest.mark.slow
@pytest.mark.parametrize("sizing", SIZINGS)
@pytest.mark.parametrize("scan", SCANS)
def test_checkmesh_on_the_pore_space_of_each_scan(tmp_path, ct_dir, scan, sizing, request):
    need_openfoam()
    if (scan, sizing) in KNOWN:
        request.applymarker(pytest.mark.xfail(strict=True, reason=KNOWN[(scan, sizing)]))
    opts = {**SCANS[scan], "keep_largest": True, "crop": CROP[scan], **SIZINGS[sizing]}
    mesh = mesher.generate(load_domain(ct_dir / scan, opts), opts)
    case = tmp_path / "case"
    write_mesh(mesh, case, "foam")
    cm = check_mesh(case)
    print(f"{scan} {sizing}: {mesh.n_tets} tets; {cm.summary()}")
    assert cm.ok and cm.failed == 0, cm.summary()
    assert cm.regions == 1, cm.summary()
    assert cm.non_orthogonality_max < 70, cm.summary()
