"""mesher.generate: defaults resolved from the domain,
named regions and patches, core errors as mesher.errors, progress and cancelling; a two-phase
mesh (box minus spheres, material both) whose regions are valid, add up to the box, and share
the interface (area = the spheres' surface within 1 %) without duplicated nodes."""
from __future__ import annotations

import math

import numpy as np
import pytest

import mesher
from mesher import Canceled, InputError, LimitError, MeshOptions, compute_stats, generate
from mesher.api import resolve_options
from mesher.domain import CsgDomain
from meshcheck_helpers import check_mesh

CENTERS = [[0.3, 0.3, 0.3], [0.7, 0.65, 0.6]]
RADII = [0.2, 0.22]
SPHERES_AREA = 4 * math.pi * sum(r * r for r in RADII)
SPHERES_VOLUME = 4 / 3 * math.pi * sum(r ** 3 for r in RADII)
UNIT = {"min": [0, 0, 0], "max": [1, 1, 1]}


def box_minus_spheres() -> CsgDomain:
    return CsgDomain({"box": UNIT, "shape": {"difference": [
        {"box": {"min": [-1, -1, -1], "max": [2, 2, 2]}},
        {"spheres": {"centers": CENTERS, "radii": RADII}}]}})


@pytest.fixture(scope="module")
def two_phase():
    return generate(box_minus_spheres(), {"material": "both", "h_max": 0.25, "h_min": 0.03125,
                                          "smooth_iterations": 2})


def test_two_phase_regions_are_valid_and_fill_the_box(two_phase):
    m = two_phase
    d = box_minus_spheres()
    check_mesh(m.__dict__, indicator=d.indicator(), box=d.box)
    assert m.region_names == {0: "inside", 1: "outside"}
    s = compute_stats(m)
    assert s["options"]["material"] == "both" and s["options"]["h_min"] == 0.03125
    resolved = compute_stats(m, MeshOptions(material="both"))["options"]  # the defaults filled in
    assert resolved["h_max"] == 0.25 and resolved["h_surface"] == 0.03125
    assert set(s["regions"]) == {"inside", "outside"}
    assert s["regions"]["inside"]["volume"] + s["regions"]["outside"]["volume"] == pytest.approx(1.0, abs=1e-6)
    assert s["volume"] == pytest.approx(1.0, abs=1e-6)
    assert s["regions"]["outside"]["volume"] == pytest.approx(SPHERES_VOLUME, rel=0.02)
    # box faces: the whole unit square each (the spheres do not touch them)
    for name in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax"):
        assert s["patches"][name]["area"] == pytest.approx(1.0, abs=1e-9)


def test_two_phase_interface_is_shared_once(two_phase):
    m = two_phase
    s = compute_stats(m)
    assert s["patches"]["interface"]["area"] == pytest.approx(SPHERES_AREA, rel=0.01)
    iface = m.faces[m.face_patch == 0]
    # listed once (outward for region 0), its nodes used by tets of both regions
    keys = np.sort(iface, axis=1)
    assert len(np.unique(keys, axis=0)) == len(iface)
    assert np.all(m.face_region[m.face_patch == 0] == 0)
    nodes = np.unique(iface)
    in_solid = np.zeros(m.n_points, bool)
    in_fluid = np.zeros(m.n_points, bool)
    in_solid[m.tets[m.region == 0].ravel()] = True
    in_fluid[m.tets[m.region == 1].ravel()] = True
    assert in_solid[nodes].all() and in_fluid[nodes].all()
    # not duplicated: no two nodes at the same place
    assert len(np.unique(m.points, axis=0)) == m.n_points


def test_inside_only_names_the_object():
    m = generate(box_minus_spheres(), {"h_max": 0.25, "h_min": 0.0625, "smooth_iterations": 0})
    assert set(np.unique(m.region)) == {0}
    assert m.region_names == {0: "inside"}
    assert set(np.unique(m.face_patch)) <= set(m.patch_names)
    assert m.patch_names[0] == "interface" and m.patch_names[6] == "zmax"


def test_unit_box_inside_the_object_has_unit_patches():
    """Patch areas of a box fully inside the object are 1 per face of the unit box."""
    d = CsgDomain({"box": UNIT, "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 5}}})
    m = generate(d, {"h_max": 0.25, "h_min": 0.125, "smooth_iterations": 0})
    s = compute_stats(m)
    assert s["volume"] == pytest.approx(1.0, abs=1e-9)
    for name in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax"):
        assert s["patches"][name]["area"] == pytest.approx(1.0, abs=1e-9)
    assert s["patches"]["interface"]["n_faces"] == 0


def test_defaults_resolved_from_the_domain():
    d = CsgDomain({"box": {"min": [0, 0, 0], "max": [2, 1, 1]}, "shape": {"sphere": {"center": [1, 0.5, 0.5], "radius": 0.4}}})
    o = resolve_options(d, None)
    assert (o.h_max, o.h_min, o.h_surface) == (0.25, 0.25 / 8, 0.25 / 8)
    assert o.roughness_voxel == pytest.approx(o.h_min / 4)  # CSG has no voxel size
    o = resolve_options(d, MeshOptions(h_max=0.1))
    assert (o.h_max, o.h_min) == (0.1, 0.1 / 8)  # CSG: h_min = h_max / 8
    o = resolve_options(d, MeshOptions(h_min=0.01))
    assert (o.h_max, o.h_min) == (0.25, 0.01)
    o = resolve_options(d, {"h_max": 0.5, "h_surface": 0.1})
    assert o.h_surface == 0.1


def test_bad_options_and_core_errors_are_input_errors():
    d = box_minus_spheres()
    with pytest.raises(InputError, match="h_max"):
        generate(d, {"h_max": -1})
    with pytest.raises(InputError, match="unknown_option|Extra inputs"):
        generate(d, {"unknown_option": 1})
    with pytest.raises(LimitError):  # the core's estimate against max_tets
        generate(d, {"h_max": 0.25, "h_min": 0.03125, "max_tets": 10})

    class FlatBox:  # a domain whose box only the core checks
        box = ((0.0, 0.0, 0.0), (1.0, 0.0, 1.0))
        voxel_size = None
        info: dict = {}

        def indicator(self):
            return d.indicator()

        def default_sizes(self):
            return 0.25, 0.03125

    with pytest.raises(InputError, match="box: max must exceed min") as err:
        generate(FlatBox(), {"h_max": 0.25})
    assert type(err.value) is InputError  # mesher.errors, not the core's CoreInputError


def test_progress_reports_stages_and_can_cancel():
    d = box_minus_spheres()
    seen = []
    generate(d, {"h_max": 0.25, "h_min": 0.0625, "smooth_iterations": 1},
             progress=lambda stage, f: seen.append((stage, f)))
    assert seen and all(0.0 <= f <= 1.0 for _, f in seen)
    assert len({s for s, _ in seen}) >= 2
    with pytest.raises(Canceled):
        generate(d, {"h_max": 0.25, "h_min": 0.0625}, progress=lambda stage, f: False)


def test_package_exports():
    assert mesher.generate is generate and mesher.Mesh is mesher.api.Mesh
    assert callable(mesher.write_mesh) and callable(mesher.compute_stats)


def test_two_phase_mesh_in_gmsh(tmp_path, two_phase):
    """The pipeline's two-phase mesh as Gmsh sees it: two volumes and seven surfaces by name."""
    from tests.support.meshfiles import gmsh_physical_groups

    m = two_phase
    (path,) = mesher.write_mesh(m, tmp_path / "two.msh")
    groups, _, _ = gmsh_physical_groups(path)
    found = {name: (dim, n) for (dim, name), n in groups.items()}
    assert found == {**{name: (3, int(np.sum(m.region == rid))) for rid, name in m.region_names.items()},
                     **{name: (2, int(np.sum(m.face_patch == pid))) for pid, name in m.patch_names.items()}}
    assert set(found) == {"inside", "outside", "interface", "xmin", "xmax", "ymin", "ymax", "zmin", "zmax"}
