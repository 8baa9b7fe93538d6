"""Writes the conformed, unsmoothed mesh of Berea 128³ (threshold 127, pores) and its voxel array
as raw files for the stand-alone smoothing driver (smooth_alone.cpp):
    .venv/bin/python bench/smooth/dump_conformed.py OUT_DIR [x0 x1 y0 y1 z0 z1]   (optional crop)
or of a volume case of the bench with its options (e.g. the reference input blob64):
    .venv/bin/python bench/smooth/dump_conformed.py OUT_DIR blob64"""
import sys, json, numpy as np
from pathlib import Path
from mesher.options import MeshOptions
from mesher.io import load_domain
from mesher.api import resolve_options
from mesher import _core
out = Path(sys.argv[1]); out.mkdir(exist_ok=True)
if len(sys.argv) == 3:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from bench.cases import make_case
    case = make_case(sys.argv[2])
    opts = MeshOptions(**case.options, smooth_iterations=0)
    dom = load_domain(Path(case.path), opts)
else:
    crop = [int(x) for x in sys.argv[2:8]] if len(sys.argv) > 2 else None
    kw = dict(threshold=127, phase="below", smooth_iterations=0)
    if crop: kw["crop"] = crop
    opts = MeshOptions(**kw)
    dom = load_domain(Path(__file__).resolve().parents[2] / "tests" / "data" / "ct" / "berea_128.tif", opts)
opts = resolve_options(dom, opts)
lo, hi = (tuple(float(x) for x in c) for c in dom.box)
raw = _core.generate(dom.indicator(), lo, hi, opts.core_dict())
a = np.ascontiguousarray(dom.array)
r = dom.rule
meta = dict(lo=lo, hi=hi, shape=a.shape, dtype=str(a.dtype), spacing=dom.spacing, origin=dom.origin,
            rule=r.phase, threshold=r.threshold, n_points=len(raw["points"]), n_tets=len(raw["tets"]),
            n_faces=len(raw["faces"]))
print(meta, raw["timings_s"])
a.tofile(out / "vol.bin")
np.ascontiguousarray(raw["points"], np.float64).tofile(out / "points.bin")
np.ascontiguousarray(raw["tets"], np.int32).tofile(out / "tets.bin")
np.ascontiguousarray(raw["faces"], np.int32).tofile(out / "faces.bin")
np.ascontiguousarray(raw["face_patch"], np.int8).tofile(out / "face_patch.bin")
(out / "meta.txt").write_text(" ".join(str(x) for x in [*a.shape, *dom.spacing, *dom.origin, r.threshold,
    1 if r.phase == "below" else 0, *lo, *hi, len(raw["points"]), len(raw["tets"]), len(raw["faces"])]) + "\n")
