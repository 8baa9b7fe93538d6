"""Components of each phase of the real CT scans (tests/data/ct), whole, at the default options:
the voxel image's (face connectivity, 8 voxels or more) against the mesh's pieces that hold one,
with the components lost, split and merged (tests/properties/components.py). The table of
docs/guarantees.md ("Small pieces and components").

    .venv/bin/python bench/components.py [SCAN ...] [--option name=value ...]

An option's value is read as JSON when it parses (min_piece_volume=0, h_min=2), else as text."""
import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import mesher  # noqa: E402
from mesher.io import load_domain  # noqa: E402
from tests.properties.components import compare, image_phase  # noqa: E402

SCANS = {
    "berea": ("berea_128.tif", {"threshold": 127}),
    "ketton": ("ketton_128x128x128_uint8.raw", {"threshold": 127, "shape": (128, 128, 128),
                                                "dtype": "uint8"}),
    "fiberform": ("fiberform_100.tif", {"threshold": "otsu", "spacing": (1.3, 1.3, 1.3)}),
    "soil": ("soil_100x128x128.npy", {"threshold": "otsu", "spacing": (1.0, 1.0, 1.5)}),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scans", nargs="*", default=list(SCANS))
    ap.add_argument("--option", action="append", default=[])
    args = ap.parse_args()
    extra = {}
    for item in args.option:
        k, _, v = item.partition("=")
        try:
            extra[k] = json.loads(v)
        except ValueError:
            extra[k] = v
    for name in args.scans:
        path, opts = SCANS[name]
        for phase in ("below", "above"):
            o = {**opts, "phase": phase, **extra}
            domain = load_domain(ROOT / "tests" / "data" / "ct" / path, o)
            domain.world = None
            t0 = time.perf_counter()
            mesh = mesher.generate(domain, o)
            r = compare(mesh, domain, 0, image_phase(domain))
            print(json.dumps({"scan": name, "phase": phase, "tets": len(mesh.tets),
                              "seconds": round(time.perf_counter() - t0, 1), **r,
                              "dropped": mesh.info["pieces_dropped"]}), flush=True)


if __name__ == "__main__":
    main()
