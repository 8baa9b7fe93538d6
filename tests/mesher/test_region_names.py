"""Region names (docs/outputs.md, "Regions and patches"): region 0 is where the input's inside
rule holds, named ``inside``, region 1 its complement, ``outside``, or the names of the
``region_names`` option; the same names in every file a writer makes, in the statistics and in
``bccmesh stats`` of the written file.

The case is the one that went wrong: the pore space of the Berea scan (``--threshold 127 --phase
below``) was called ``solid``."""
from __future__ import annotations

import re

import meshio
import numpy as np
import pytest
from pydantic import ValidationError

from mesher import InputError, MeshOptions, compute_stats, generate, write_mesh
from mesher.io import load_domain
from mesher.stats import read_mesh

PORE_OPTIONS = {"threshold": 127, "phase": "below", "crop": (0, 16, 0, 16, 0, 16)}
FAST = {"h_min": 2.0, "h_max": 8.0, "smooth_iterations": 0}


@pytest.fixture(scope="module")
def berea_pore(ct_dir):
    return load_domain(ct_dir / "berea_128.tif", PORE_OPTIONS)


def names_in_file(path, mesh) -> set[str]:
    """The region names a file carries, read by a reader that is not ours."""
    suffix = path.suffix
    if suffix == ".inp":  # *ELSET, ELSET=<name> lines
        return set(re.findall(r"^\*ELSET, ELSET=(\S+)$", path.read_text(), flags=re.M))
    m = meshio.read(str(path), file_format="gmsh" if suffix in (".msh", ".msh22") else None)
    if suffix in (".msh", ".msh22"):  # name -> [tag, dim]: the volumes
        return {k for k, v in m.field_data.items() if int(np.ravel(v)[1]) == 3}
    return set(m.field_data)  # vtu: name -> [id] of the regions


def test_pore_space_is_named_inside_everywhere(berea_pore, tmp_path):
    m = generate(berea_pore, {**FAST, "material": "both"})
    assert m.region_names == {0: "inside", 1: "outside"}
    s = compute_stats(m)
    assert set(s["regions"]) == {"inside", "outside"}
    # region 0 is the pore space: the voxels <= 127 (20 % of Berea)
    assert s["regions"]["inside"]["volume_fraction"] == pytest.approx(
        berea_pore.voxel_fraction(), abs=0.03)
    for name in ("m.msh", "m.msh22", "m.vtu", "m.inp"):
        write_mesh(m, tmp_path / name)
        assert names_in_file(tmp_path / name, m) == {"inside", "outside"}, name
        assert set(read_mesh(tmp_path / name).region_names.values()) == {"inside", "outside"}, name
    # XDMF carries region ids only: bccmesh stats names them by the same rule
    write_mesh(m, tmp_path / "m.xdmf")
    back = read_mesh(tmp_path / "m.xdmf")
    assert back.region_names == {0: "inside", 1: "outside"}
    np.testing.assert_array_equal(back.region, m.region)


def test_region_names_option_names_them_for_what_they_are(berea_pore, tmp_path):
    m = generate(berea_pore, {**FAST, "material": "both", "region_names": ("pore", "grain")})
    assert m.region_names == {0: "pore", 1: "grain"}
    s = compute_stats(m)
    assert set(s["regions"]) == {"pore", "grain"} and s["regions"]["pore"]["id"] == 0
    for name in ("m.msh", "m.msh22", "m.vtu", "m.inp"):
        write_mesh(m, tmp_path / name)
        assert names_in_file(tmp_path / name, m) == {"pore", "grain"}, name
        assert set(compute_stats(read_mesh(tmp_path / name))["regions"]) == {"pore", "grain"}, name
    # one phase: its own name
    m = generate(berea_pore, {**FAST, "material": "outside", "region_names": ("pore", "grain")})
    assert m.region_names == {1: "grain"}


@pytest.mark.parametrize("names", [("pore", "pore"), ("two words", "b"), ("a,b", "c"),
                                   ('q"', "c"), ("", "c"), ("1st", "c"), ("x" * 65, "c")])
def test_bad_region_names_are_refused(names):
    assert MeshOptions(region_names=("pore-space", "grain_2")).region_names == ("pore-space", "grain_2")
    with pytest.raises(ValidationError):
        MeshOptions(region_names=names)


def test_region_names_may_not_be_patch_names(berea_pore):
    with pytest.raises(InputError) as e:
        generate(berea_pore, {**FAST, "region_names": ("interface", "grain")})
    assert e.value.field == "region_names" and "patch name" in str(e.value)
    with pytest.raises(InputError) as e:
        generate(berea_pore, {**FAST, "region_names": ("pore", "wall"), "material": "both",
                              "inlet_length": 2.0})
    assert e.value.field == "region_names" and "'wall'" in str(e.value)
