"""Writers: every format round-trips through meshio over the shared synthetic
meshes; Gmsh itself lists our physical groups by name with our element counts; files appear
atomically; writing needs little memory beyond the mesh's own."""
from __future__ import annotations

import os
import signal

import meshio
import numpy as np
import pytest

from mesher import _core_testing, write_mesh
from mesher.errors import InputError
from mesher.io.writers import writers
from test_writers_meshes import big_mesh, box_mesh
from tests.support.meshfiles import gmsh_physical_groups

#: the formats meshio reads back, with a file name for each (Gmsh 2.2 is a .msh like 4.1)
FORMATS = {"msh": "m.msh", "msh22": "m22.msh", "vtu": "m.vtu", "xdmf": "m.xdmf", "inp": "m.inp"}
#: the finite-volume formats, read back by OpenFOAM in tests/solvers and by test_writers_solvers
SOLVER_FORMATS = {"foam", "fluent"}


@pytest.fixture(scope="module")
def two_phase():
    return box_mesh(3, split_x=0.5)


def _read(path):
    return meshio.read(str(path), file_format="gmsh" if str(path).endswith(".msh") else None)


def _sorted_rows(a):
    a = np.sort(np.asarray(a), axis=1)
    return a[np.lexsort(a.T[::-1])]


def test_registry_has_every_cli_format():
    assert set(writers()) == set(FORMATS) | SOLVER_FORMATS


@pytest.mark.parametrize("ascii", [False, True], ids=["binary", "ascii"])
@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_points_tets_regions(tmp_path, two_phase, fmt, ascii):
    m = two_phase
    files = write_mesh(m, tmp_path / FORMATS[fmt], fmt, options={"ascii": ascii})
    assert all(f.is_file() for f in files)
    r = _read(files[0])
    np.testing.assert_array_equal(r.points, m.points)
    tets = np.concatenate([c.data for c in r.cells if c.type == "tetra"])
    assert len(tets) == m.n_tets
    # Gmsh groups the tets by region; every format keeps each tet's node order (orientation).
    np.testing.assert_array_equal(np.sort(tets.view("i8,i8,i8,i8") if tets.dtype == np.int64 else
                                          tets.astype(np.int64).view("i8,i8,i8,i8"), axis=0),
                                  np.sort(m.tets.astype(np.int64).view("i8,i8,i8,i8"), axis=0))
    # Region per tet, by name where the format has names.
    if fmt in ("msh", "msh22"):
        tag_name = {int(v[0]): k for k, v in r.field_data.items() if int(v[1]) == 3}
        blocks = [(c.data, r.cell_data["gmsh:physical"][i]) for i, c in enumerate(r.cells) if c.type == "tetra"]
        for rid, name in m.region_names.items():
            ours = m.tets[m.region == rid]
            theirs = np.concatenate([d[np.array([tag_name[int(t)] == name for t in tags])] for d, tags in blocks])
            np.testing.assert_array_equal(_sorted_rows(theirs), _sorted_rows(ours))
    elif fmt in ("vtu", "xdmf"):
        np.testing.assert_array_equal(tets, m.tets)
        np.testing.assert_array_equal(r.cell_data["region"][0], m.region)
    else:  # inp: an element set per region
        for rid, name in m.region_names.items():
            np.testing.assert_array_equal(r.cell_sets[name][0], np.flatnonzero(m.region == rid))


def test_vtu_quality_and_patch_file(tmp_path, two_phase):
    m = two_phase
    vol, patches = write_mesh(m, tmp_path / "m.vtu")
    assert patches.name == "m_patches.vtu"
    r = meshio.read(str(vol))
    np.testing.assert_allclose(r.cell_data["quality"][0], _core_testing.tet_metrics(m.points, m.tets)["q"], rtol=0, atol=0)
    assert {k: int(v[0]) for k, v in r.field_data.items()} == {"solid": 0, "fluid": 1}
    s = meshio.read(str(patches))
    np.testing.assert_array_equal(s.points, m.points)
    np.testing.assert_array_equal(s.cells[0].data, m.faces)
    np.testing.assert_array_equal(s.cell_data["patch"][0], m.face_patch)
    np.testing.assert_array_equal(s.cell_data["region"][0], m.face_region)
    assert {k: int(v[0]) for k, v in s.field_data.items()} == {v: k for k, v in m.patch_names.items()}


@pytest.mark.parametrize("ascii", [False, True], ids=["binary", "ascii"])
@pytest.mark.parametrize("fmt", ["msh", "msh22"])
def test_gmsh_lists_physical_groups_by_name(tmp_path, two_phase, fmt, ascii):
    m = two_phase
    (path,) = write_mesh(m, tmp_path / FORMATS[fmt], fmt, options={"ascii": ascii})
    head = path.read_bytes()[:20]
    assert head.startswith(b"$MeshFormat\n" + (b"4.1" if fmt == "msh" else b"2.2")
                           + (b" 0 8\n" if ascii else b" 1 8\n"))
    found, node_tags, coords = gmsh_physical_groups(path)
    expected = {(3, name): int(np.sum(m.region == rid)) for rid, name in m.region_names.items()}
    expected.update({(2, name): int(np.sum(m.face_patch == pid)) for pid, name in m.patch_names.items()})
    assert found == expected
    order = np.argsort(node_tags)
    np.testing.assert_array_equal(coords.reshape(-1, 3)[order], m.points)


def test_format_from_extension_and_errors(tmp_path, two_phase):
    with pytest.raises(InputError, match="extension"):
        write_mesh(two_phase, tmp_path / "m.stl")
    with pytest.raises(InputError, match="unknown format"):
        write_mesh(two_phase, tmp_path / "m.msh", format="obj")
    (p,) = write_mesh(two_phase, tmp_path / "m.dat", format="msh")
    assert p.read_bytes().startswith(b"$MeshFormat\n4.1 1 8\n")


def test_files_appear_atomically(tmp_path, two_phase, monkeypatch):
    write_mesh(two_phase, tmp_path / "ok.msh")
    assert sorted(os.listdir(tmp_path)) == ["ok.msh"]  # no temporary left behind
    assert (os.stat(tmp_path / "ok.msh").st_mode & 0o777) == 0o666 & ~_umask()
    # A writer that fails half-way leaves neither the target nor a temporary.
    import mesher.io.writers._gmsh_common as common

    def boom(*a, **k):
        yield 0, np.zeros((1, 4), np.int64)
        raise OSError("disk full")

    monkeypatch.setattr("mesher.io.writers.gmsh41.connectivity_chunks", boom)
    with pytest.raises(OSError, match="disk full"):
        write_mesh(two_phase, tmp_path / "bad.msh")
    assert sorted(os.listdir(tmp_path)) == ["ok.msh"]
    assert common.CHUNK > 0


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def _rss_kib(field: str) -> int:
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(field)


@pytest.mark.parametrize("fmt", ["msh", "msh22", "vtu"])
def test_writing_needs_less_extra_memory_than_the_mesh(tmp_path, fmt):
    """Writing must not need more than about twice the mesh's own memory. Measured as
    the rise of this process's peak RSS (reset through /proc/self/clear_refs) while writing a
    2 M-tet mesh, C++ allocations (the quality of vtu) included."""
    m = big_mesh(70)
    write_mesh(box_mesh(2), tmp_path / ("warm." + fmt))  # imports and first-use allocations
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # reset VmHWM to the current RSS
    before = _rss_kib("VmRSS")
    write_mesh(m, tmp_path / FORMATS[fmt], fmt)
    extra = (_rss_kib("VmHWM") - before) * 1024
    assert extra < 1.0 * m.nbytes(), (extra, m.nbytes())


def test_reading_with_gmsh_leaves_sigpipe_ignored(tmp_path, two_phase):
    """Gmsh's initialize sets SIGPIPE back to its default action; the reading helper ignores it
    again, as Python does, so that a later test whose server closes a socket mid-request gets
    BrokenPipeError instead of ending the test process without a word."""
    path = tmp_path / "box.msh"
    write_mesh(two_phase, path)
    gmsh_physical_groups(path)
    ignored = int(next(line for line in open("/proc/self/status")
                       if line.startswith("SigIgn")).split()[1], 16)
    assert ignored >> (signal.SIGPIPE - 1) & 1
