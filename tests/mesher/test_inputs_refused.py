"""Inputs that used to be meshed silently as something else: a truncated TIFF read as a thinner
volume, a 2-D array read as a slab one voxel thick, an empty mesh written as a file with exit 0.
Each is refused with one line naming the file, or (a TIFF cut after its last byte) read whole."""
from __future__ import annotations

import io
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tifffile

from mesher.errors import InputError
from mesher.io import load_domain, peek_volume, read_volume

BCCMESH = [sys.executable, "-m", "mesher.cli"]
N_EVEN = 77  # evenly spaced truncation lengths, besides the cuts at every page directory


def ifd_offsets(data: bytes) -> list[int]:
    """Byte offsets of the page directories of a classic little-endian TIFF."""
    assert data[:4] == b"II*\x00"
    out, off = [], struct.unpack("<I", data[4:8])[0]
    while off:
        out.append(off)
        n = struct.unpack("<H", data[off:off + 2])[0]
        off = struct.unpack("<I", data[off + 2 + 12 * n:off + 6 + 12 * n])[0]
    return out


def truncation_lengths(data: bytes) -> list[int]:
    """77 evenly spaced lengths, and cuts just before, inside and just after every 4th page
    directory and its next-page pointer (where a reader that follows the chain loosely stops
    early without noticing), and one byte short of the whole file."""
    n = len(data)
    lengths = {int(x) for x in np.linspace(0, n - 1, N_EVEN)}
    for off in ifd_offsets(data)[::4]:
        count = struct.unpack("<H", data[off:off + 2])[0]
        end = off + 2 + 12 * count + 4
        lengths.update(x for x in (off, off + 1, off + 2, end - 4, end - 1, end, end + 1) if x < n)
    lengths.add(n - 1)
    return sorted(lengths)


def _stacks(ct_dir: Path, tmp_path: Path) -> dict[str, Path]:
    a = (np.arange(24 * 40 * 48) % 253).astype(np.uint8).reshape(24, 40, 48)
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, a)  # uncompressed, tifffile's "shaped" description
    pages = tmp_path / "pages.tif"
    with tifffile.TiffWriter(pages) as w:  # one page at a time, no description of the stack
        for z in a:
            w.write(z, description=None, metadata=None, compression="zlib")
    imagej = tmp_path / "imagej.tif"
    tifffile.imwrite(imagej, a, imagej=True, metadata={"axes": "ZYX"})
    return {"berea": ct_dir / "berea_128.tif", "plain": plain, "pages": pages, "imagej": imagej}


@pytest.mark.parametrize("kind", ["berea", "plain", "pages", "imagej"])
def test_every_truncated_tiff_is_refused_or_read_whole(ct_dir, tmp_path, kind):
    src = _stacks(ct_dir, tmp_path)[kind]
    data = src.read_bytes()
    whole = read_volume(src).array
    assert whole.ndim == 3 and whole.shape[0] > 1
    lengths = truncation_lengths(data)
    assert len(lengths) >= N_EVEN
    cut = tmp_path / f"cut_{kind}.tif"
    accepted: list[int] = []
    for n in lengths:
        cut.write_bytes(data[:n])
        try:
            got = read_volume(cut).array
        except InputError as e:
            msg = str(e)
            assert "\n" not in msg and msg.startswith(f"{cut.name}: "), (n, msg)
            continue
        # read: only when the cut took bytes nothing refers to (tifffile pads its files)
        assert got.shape == whole.shape and np.array_equal(got, whole), (n, got.shape)
        accepted.append(n)
    assert all(n > len(data) - 64 for n in accepted), accepted
    cut.write_bytes(data)
    assert np.array_equal(read_volume(cut).array, whole)


def test_a_truncated_tiff_is_refused_before_the_data_are_read(ct_dir, tmp_path):
    """The cut of the report (50 000 bytes of berea_128.tif: 57 whole pages of 128) is found
    from the page directories, by the header check the service runs before queuing."""
    cut = tmp_path / "berea_cut.tif"
    cut.write_bytes((ct_dir / "berea_128.tif").read_bytes()[:50_000])
    with pytest.raises(InputError) as info:
        peek_volume(cut)
    assert info.value.field == "data" and "truncated" in str(info.value)


def test_a_2d_array_is_not_a_volume(tmp_path):
    p = tmp_path / "flat.npy"
    np.save(p, np.ones((20, 30), np.uint8))
    for fn in (peek_volume, read_volume):
        with pytest.raises(InputError) as info:
            fn(p)
        assert info.value.field == "shape" and "3-D" in str(info.value)
        assert str(info.value).startswith("flat.npy: shape: ")
    q = tmp_path / "flat.npz"
    np.savez(q, a=np.ones((20, 30), np.uint8))
    with pytest.raises(InputError, match="3-D"):
        peek_volume(q)
    # a 3-D array one slice thick is a volume, said so by its shape
    np.save(p, np.ones((1, 20, 30), np.uint8))
    assert read_volume(p).array.shape == (1, 20, 30)


def test_a_single_2d_tiff_is_not_a_volume_but_a_zip_of_slices_is(tmp_path):
    import zipfile

    one = tmp_path / "slice.tif"
    tifffile.imwrite(one, np.ones((20, 30), np.uint8))
    with pytest.raises(InputError, match="3-D"):
        peek_volume(one)
    z = tmp_path / "slices.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for i in range(3):
            buf = io.BytesIO()
            tifffile.imwrite(buf, np.full((20, 30), i, np.uint8))
            zf.writestr(f"s{i}.tif", buf.getvalue())
    v = read_volume(z)
    assert v.array.shape == (3, 20, 30) and list(v.array[:, 0, 0]) == [0, 1, 2]


def test_cli_refuses_a_2d_npy_with_exit_2(tmp_path):
    np.save(tmp_path / "flat.npy", np.ones((20, 30), np.uint8))
    r = subprocess.run(BCCMESH + ["mesh", "flat.npy", "-o", "o.msh", "--threshold", "0",
                                  "--phase", "above"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("bccmesh: error: flat.npy: shape: ")
    assert "3-D" in r.stderr and not (tmp_path / "o.msh").exists()


def test_cli_empty_mesh_exits_nonzero_with_one_line(ct_dir, tmp_path):
    """An 8-bit scan has no voxel at or above 300: nothing to mesh. The service fails this job
    with `the mesh is empty`; the CLI says the same and writes no file."""
    r = subprocess.run(BCCMESH + ["mesh", str(ct_dir / "berea_128.tif"), "-o", "o.msh",
                                  "--stats", "s.json", "--threshold", "300", "--phase", "above",
                                  "--h-max", "32", "--h-min", "16"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("bccmesh: error: berea_128.tif: "), r.stderr
    assert "the mesh is empty" in lines[0] and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_grey_volume_without_a_rule_is_refused_from_its_header(tmp_path):
    """The rule a volume needs follows from its dtype alone: the header check refuses a grey
    volume without one (what the service runs before queuing), as loading it does."""
    from mesher.io import check_rule_applies

    p = tmp_path / "grey.npy"
    np.save(p, np.zeros((4, 4, 4), np.uint8))
    _shape, dtype = peek_volume(p)
    with pytest.raises(InputError) as info:
        check_rule_applies(dtype, {}, "grey.npy")
    assert info.value.field == "threshold" and "inside rule" in str(info.value)
    with pytest.raises(InputError) as loaded:
        load_domain(p)
    assert str(loaded.value) == str(info.value)
    check_rule_applies(dtype, {"threshold": 1, "phase": "above"}, "grey.npy")
    check_rule_applies(np.dtype(bool), {}, "mask.npy")
    with pytest.raises(InputError, match="labels"):
        check_rule_applies(np.dtype("float32"), {"labels": [1]}, "f.npy")
    with pytest.raises(InputError, match="boolean"):
        check_rule_applies(np.dtype(bool), {"threshold": 0.5, "phase": "above"}, "mask.npy")
