"""Channel set-up (paper §5, Fig. 11): the sample padded with empty sections
along the flow axis; patches inlet, outlet, wall, interface. Inlet and outlet areas equal the
channel's cross-section, the wall its side area, and the volume the sample's fluid volume plus
the two empty sections."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher import InputError, MeshOptions, compute_stats, generate
from mesher.channel import CHANNEL_PATCH_NAMES, ChannelSetup
from mesher.domain import CsgDomain, InsideRule, VoxelDomain
from meshcheck_helpers import check_mesh

CENTERS = [[0.3, 0.3, 0.3], [0.7, 0.65, 0.6]]
RADII = [0.2, 0.22]
SPHERES_VOLUME = 4 / 3 * math.pi * sum(r ** 3 for r in RADII)


def spheres_sample() -> CsgDomain:
    return CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                      "shape": {"spheres": {"centers": CENTERS, "radii": RADII}}})


def enclosed_volume(points, faces) -> float:
    """Volume enclosed by closed triangle surfaces (divergence theorem), orientation-free."""
    p = points[faces]
    return abs(float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum()) / 6.0)


def test_setup_from_options():
    assert ChannelSetup.from_options(MeshOptions()) is None
    c = ChannelSetup.from_options(MeshOptions(inlet_length=2, outlet_length=1))
    assert (c.axis_name, c.inlet_length, c.outlet_length) == ("x", 2.0, 1.0)
    c = ChannelSetup.from_options(MeshOptions(orientation="rotated", inlet_length=1))
    assert c.axis_name == "y"  # the faces the rotated lattice cannot match (paper §3.1)
    c = ChannelSetup.from_options(MeshOptions(orientation="rotated", flow_axis="z"))
    assert c.axis_name == "z" and c.box((0, 0, 0), (1, 2, 3)) == ((0, 0, 0), (1, 2, 3))
    c = ChannelSetup(axis=2, inlet_length=0.5, outlet_length=0.25)
    assert c.box((0, 0, 0), (1, 2, 3)) == ((0, 0, -0.5), (1, 2, 3.25))
    # core patches 0 interface, 1..6 xmin..zmax -> interface, wall x4, inlet (zmin), outlet (zmax)
    assert [CHANNEL_PATCH_NAMES[i] for i in c.patch_map()] == \
        ["interface", "wall", "wall", "wall", "wall", "inlet", "outlet"]


def test_csg_shape_is_clipped_to_the_sample():
    # A halfspace reaching past the sample must not fill the empty sections.
    d = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                   "shape": {"halfspace": {"point": [0, 0, 0.5], "normal": [0, 0, 1]}}})
    c = ChannelSetup(axis=0, inlet_length=1.0, outlet_length=1.0)
    padded = c.apply(d)
    assert padded.box == ((-1.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    probe = np.array([[-0.5, 0.5, 0.25], [0.5, 0.5, 0.25], [1.5, 0.5, 0.25], [0.5, 0.5, 0.75]])
    before = d.indicator().values(probe)
    after = padded.indicator().values(probe)
    assert np.sign(before[1]) == np.sign(after[1])          # the sample unchanged
    assert before[0] * before[2] > 0 and np.sign(before[0]) == np.sign(before[1])  # reaches out
    assert after[0] > 0 and after[2] > 0                     # the sections are empty


@pytest.mark.parametrize("orientation,flow_axis,axis", [("aligned", "x", 0), ("rotated", None, 1)])
def test_channel_patches_and_volume(orientation, flow_axis, axis):
    opts = {"material": "outside", "h_max": 0.25, "h_min": 0.0625, "smooth_iterations": 1,
            "orientation": orientation, "flow_axis": flow_axis, "inlet_length": 0.5, "outlet_length": 0.25}
    m = generate(spheres_sample(), opts)
    padded = ChannelSetup(axis, 0.5, 0.25).apply(spheres_sample())
    check_mesh(m.__dict__, indicator=padded.indicator())
    assert m.patch_names == {0: "interface", 1: "inlet", 2: "outlet", 3: "wall"}
    assert m.region_names == {1: "outside"}
    s = compute_stats(m)
    p = s["patches"]
    length = 1.0 + 0.5 + 0.25
    assert p["inlet"]["area"] == pytest.approx(1.0, abs=1e-9)     # cross-section 1 x 1
    assert p["outlet"]["area"] == pytest.approx(1.0, abs=1e-9)
    assert p["wall"]["area"] == pytest.approx(4 * length, abs=1e-9)  # perimeter x length
    # inlet and outlet lie across the flow axis, at the channel's ends
    inlet = m.points[np.unique(m.faces[m.face_patch == 1])]
    outlet = m.points[np.unique(m.faces[m.face_patch == 2])]
    assert np.all(inlet[:, axis] == -0.5) and np.all(outlet[:, axis] == 1.25)
    # volume = sample fluid volume (1 - the spheres as meshed) + the two empty sections: exact
    spheres = enclosed_volume(m.points, m.faces[m.face_patch == 0])
    assert s["volume"] == pytest.approx((1.0 - spheres) + 0.5 + 0.25, abs=1e-9)
    assert spheres == pytest.approx(SPHERES_VOLUME, rel=0.05)
    assert s["box_volume"] == pytest.approx(length)


def test_voxel_channel_pads_with_fluid():
    # A 12^3 scan of a ball (spacing 0.5), flow along z, 4-voxel inlet and outlet sections.
    n, sp = 12, 0.5
    c = (np.arange(n) + 0.5) * sp
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    ball = (x - 3) ** 2 + (y - 3) ** 2 + (z - 3) ** 2 <= 1.8 ** 2
    d = VoxelDomain(ball, spacing=(sp, sp, sp), rule=InsideRule(kind="bool"))
    m = generate(d, {"material": "outside", "flow_axis": "z", "inlet_length": 2.0,
                     "outlet_length": 2.0, "smooth_iterations": 1})
    s = compute_stats(m)
    side, length = n * sp, n * sp + 4.0
    assert s["patches"]["inlet"]["area"] == pytest.approx(side * side, abs=1e-9)
    assert s["patches"]["outlet"]["area"] == pytest.approx(side * side, abs=1e-9)
    assert s["patches"]["wall"]["area"] == pytest.approx(4 * side * length, abs=1e-9)
    solid = enclosed_volume(m.points, m.faces[m.face_patch == 0])
    assert s["volume"] == pytest.approx(side * side * length - solid, abs=1e-9)
    assert solid == pytest.approx(ball.sum() * sp ** 3, rel=0.1)


# --- the fluid is the object: the pore space of a scan (docs/outputs.md, "Channel set-up") ----

def grains_scan(n=12, sp=0.5):
    """A uint8 scan, 255 = a grain (a ball), 0 = pore; ``--threshold 127 --phase below`` makes
    the pore space the object (inside)."""
    c = (np.arange(n) + 0.5) * sp
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    grain = (x - 3) ** 2 + (y - 3) ** 2 + (z - 3) ** 2 <= 1.8 ** 2
    return np.where(grain, 255, 0).astype(np.uint8), grain


def test_pore_space_channel_sections_are_pore():
    # material inside (the default) meshes the pore space: the sections must be pore too, so
    # that inlet and outlet are whole cross-sections
    n, sp = 12, 0.5
    a, grain = grains_scan(n, sp)
    d = VoxelDomain(a, spacing=(sp, sp, sp), rule=InsideRule("threshold", threshold=127.5, phase="below"))
    m = generate(d, {"flow_axis": "z", "inlet_length": 2.0, "outlet_length": 1.5,
                     "smooth_iterations": 1})
    assert m.region_names == {0: "inside"}
    check_mesh(m.__dict__)
    s = compute_stats(m)
    side, length = n * sp, n * sp + 3.5
    assert s["patches"]["inlet"]["area"] == pytest.approx(side * side, abs=1e-9)
    assert s["patches"]["outlet"]["area"] == pytest.approx(side * side, abs=1e-9)
    assert s["patches"]["wall"]["area"] == pytest.approx(4 * side * length, abs=1e-9)
    inlet = m.points[np.unique(m.faces[m.face_patch == 1])]
    assert np.all(inlet[:, 2] == -2.0)
    grain_meshed = enclosed_volume(m.points, m.faces[m.face_patch == 0])
    assert grain_meshed == pytest.approx(grain.sum() * sp ** 3, rel=0.1)
    assert s["volume"] == pytest.approx(side * side * length - grain_meshed, abs=1e-9)
    # the padding, as the statistics record it: 4 and 3 voxels of pore (uint8 0) along z
    assert s["preprocessing"]["channel"] == {
        "flow_axis": "z", "inlet_length": 2.0, "outlet_length": 1.5, "fluid": "inside",
        "padding_voxels": {"lo_xyz": [0, 0, 4], "hi_xyz": [0, 0, 3], "fill": 0.0}}


def test_pore_space_of_a_csg_sample():
    # the object is the pore space around two spheres (box minus spheres), meshed alone
    pores = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                       "shape": {"difference": [{"box": {"min": [-1, -1, -1], "max": [2, 2, 2]}},
                                                {"spheres": {"centers": CENTERS, "radii": RADII}}]}})
    fast = {"h_max": 0.25, "h_min": 0.0625, "smooth_iterations": 1, "inlet_length": 0.5,
            "outlet_length": 0.25}
    m = generate(pores, fast)
    check_mesh(m.__dict__)
    s = compute_stats(m)
    assert s["preprocessing"]["channel"]["fluid"] == "inside"
    assert s["patches"]["inlet"]["area"] == pytest.approx(1.0, abs=1e-9)
    assert s["patches"]["outlet"]["area"] == pytest.approx(1.0, abs=1e-9)
    spheres = enclosed_volume(m.points, m.faces[m.face_patch == 0])
    assert spheres == pytest.approx(SPHERES_VOLUME, rel=0.05)
    assert s["volume"] == pytest.approx(1.0 - spheres + 0.75, abs=1e-9)
    # both phases, the fluid named: the sections join region 0 (inside), the spheres stay 1
    m = generate(pores, {**fast, "material": "both", "fluid": "inside"})
    check_mesh(m.__dict__)
    s = compute_stats(m)
    assert np.all(m.face_region[m.face_patch == 1] == 0) and np.all(m.face_region[m.face_patch == 2] == 0)
    assert s["patches"]["inlet"]["area"] == pytest.approx(1.0, abs=1e-9)
    spheres = s["regions"]["outside"]["volume"]
    assert spheres == pytest.approx(SPHERES_VOLUME, rel=0.05)
    assert s["regions"]["inside"]["volume"] == pytest.approx(1.0 - spheres + 0.75, abs=1e-6)


def test_sections_of_a_phase_not_meshed_are_refused():
    with pytest.raises(InputError) as e:
        generate(spheres_sample(), {"material": "inside", "fluid": "outside", "inlet_length": 0.5})
    assert e.value.field == "fluid" and "no faces" in str(e.value)
    with pytest.raises(InputError) as e:
        generate(spheres_sample(), {"material": "outside", "fluid": "inside", "outlet_length": 0.5})
    assert e.value.field == "fluid"


def test_the_service_refuses_sections_not_meshed_at_submit():
    # the options parser of POST /v1/jobs: a 422 problem naming the option, before queuing
    from service.jobs import parse_options
    from service.problems import Problem

    with pytest.raises(Problem) as e:
        parse_options({"material": "inside", "fluid": "outside", "inlet_length": 1.0})
    body = e.value.body()
    assert body["status"] == 422 and body["field"] == "options.fluid", body
    assert parse_options({"material": "inside", "fluid": "inside", "inlet_length": 1.0}).fluid == "inside"


def test_an_empty_inlet_is_refused():
    # the spheres do not touch the box: meshing them with a flow axis and no sections leaves
    # the inlet and outlet without a face
    with pytest.raises(InputError) as e:
        generate(spheres_sample(), {"flow_axis": "x", "h_max": 0.25, "h_min": 0.0625,
                                    "smooth_iterations": 0})
    assert e.value.field == "inlet_length" and "inlet has no faces" in str(e.value)


def test_cli_meshes_the_pore_space_of_berea_in_a_channel(tmp_path, ct_dir):
    import json
    import subprocess
    import sys

    out, stats = tmp_path / "pore.msh", tmp_path / "pore.json"
    cmd = [sys.executable, "-m", "mesher.cli", "mesh", str(ct_dir / "berea_128.tif"), "-o", str(out),
           "--stats", str(stats), "--threshold", "127", "--phase", "below",
           "--crop", "0", "20", "0", "20", "0", "20", "--h-min", "2", "--smooth-iterations", "0",
           "--inlet-length", "4", "--outlet-length", "3"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(stats.read_text())
    for name in ("inlet", "outlet"):  # whole 20 x 20 voxel cross-sections
        assert s["patches"][name]["n_faces"] > 0
        assert s["patches"][name]["area"] == pytest.approx(400.0, abs=1e-9)
    assert set(s["regions"]) == {"inside"}
    assert s["preprocessing"]["channel"]["padding_voxels"] == {"lo_xyz": [4, 0, 0],
                                                              "hi_xyz": [3, 0, 0], "fill": 0.0}
    # the sample's fluid with the meshed phase of the other fluid refused: one line, exit 2
    r = subprocess.run(cmd + ["--fluid", "outside"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "fluid" in r.stderr
