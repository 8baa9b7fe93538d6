"""Bad input is refused with a typed, one-line error that names the file and the field, before
any large allocation. Each refusal runs under tracemalloc (numpy reports its
allocations there) and must stay far below the size the file claims."""
from __future__ import annotations

import io
import json
import os
import pathlib
import tracemalloc
import zipfile

import numpy as np
import pytest
import skimage.filters  # noqa: F401  (imported here so that no refusal counts module imports)

import mesher.preprocess  # noqa: F401

from mesher.errors import InputError, LimitError
from mesher.io import DEFAULT_MAX_VOXELS, load_domain, peek_volume, read_volume

from test_readers_helpers import WRITERS

SMALL = 4 << 20  # a refusal allocates less than 4 MiB


def refused(fn, *args, exc=InputError, **kw):
    tracemalloc.start()
    try:
        with pytest.raises(exc) as info:
            fn(*args, **kw)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    e = info.value
    msg = str(e)
    assert "\n" not in msg and "Traceback" not in msg
    assert peak < SMALL, f"refusal allocated {peak} bytes"
    return e


def npy_header(shape, dtype="|u1") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False,
                                               "shape": tuple(shape)})
    return buf.getvalue()


def test_truncated_raw(tmp_path):
    p = tmp_path / "scan.raw"
    p.write_bytes(bytes(1000))
    e = refused(read_volume, p, {"shape": (10, 10, 11), "dtype": "uint8"})
    assert e.source == "scan.raw" and "scan.raw" in str(e)
    assert "1000" in str(e) and "1100" in str(e)
    e = refused(read_volume, p, {"shape": (10, 10, 6), "dtype": "uint16"})
    assert e.field == "data" and "1200" in str(e)
    e = refused(read_volume, p, {"shape": (10, 10, 9), "dtype": "uint8"})  # longer than shape
    assert e.field == "shape"
    e = refused(read_volume, p, {"dtype": "uint8"})
    assert e.field == "shape" and "scan.raw" in str(e)


@pytest.mark.parametrize("fmt", ["npy", "nrrd_raw", "nii", "mha", "mhd", "tif"])
def test_header_larger_than_data(tmp_path, fmt):
    a = np.zeros((40, 40, 40), np.uint8)
    path, opts = WRITERS[fmt](tmp_path, a, (1, 1, 1), (0, 0, 0))
    data = path if fmt != "mhd" else path.with_suffix(".raw")
    size = data.stat().st_size
    os.truncate(data, size // 2)
    e = refused(peek_volume, path, opts)
    assert isinstance(e, InputError) and e.field == "data"
    assert path.name in str(e)
    refused(read_volume, path, opts)


@pytest.mark.parametrize("fmt", ["nii_gz", "nrrd", "mha_zlib", "tiff_deflate"])
def test_truncated_compressed(tmp_path, fmt):
    a = (np.arange(40 * 40 * 40) % 251).astype(np.uint8).reshape(40, 40, 40)
    path, opts = WRITERS[fmt](tmp_path, a, (1, 1, 1), (0, 0, 0))
    os.truncate(path, path.stat().st_size * 2 // 3)
    e = refused(read_volume, path, opts)
    assert path.name in str(e)


def test_shape_over_max_voxels(tmp_path):
    p = tmp_path / "huge.npy"
    p.write_bytes(npy_header((4000, 4000, 4000)) + bytes(100))
    e = refused(peek_volume, p, exc=LimitError)
    assert e.limit == "max_voxels" and e.value == 4000 ** 3 and e.field == "shape"
    assert "huge.npy" in str(e) and str(DEFAULT_MAX_VOXELS) in str(e)
    # the setting, given by the caller (the service passes BCCMESH_MAX_VOXELS)
    np.save(p, np.zeros((20, 20, 20), np.uint8))
    e = refused(read_volume, p, max_voxels=7999, exc=LimitError)
    assert e.value == 8000
    assert read_volume(p, max_voxels=8000).array.shape == (20, 20, 20)
    # a raw file's shape option is the header
    raw = tmp_path / "huge.raw"
    raw.write_bytes(bytes(10))
    e = refused(read_volume, raw, {"shape": (5000, 5000, 5000), "dtype": "float64"},
                exc=LimitError)
    assert e.limit == "max_voxels"


def _bomb_member(n_bytes: int) -> bytes:
    """The compressed stream of n_bytes zeros, written chunk by chunk (no big buffer)."""
    import zlib
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    chunk = bytes(1 << 20)
    out = [c.compress(chunk) for _ in range(n_bytes >> 20)]
    out.append(c.flush())
    return b"".join(out)


@pytest.mark.parametrize("kind", ["declared", "header", "lying"])
def test_npz_bomb(tmp_path, kind):
    p = tmp_path / "bomb.npz"
    n = 64 << 20  # 64 MiB of zeros inflate from 64 KiB: seven times the cap below
    if kind == "declared":  # the zip's directory declares a huge member
        hdr = npy_header((n,))
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
            with zf.open("a.npy", "w", force_zip64=True) as fh:
                fh.write(hdr)
                for _ in range(n >> 20):
                    fh.write(bytes(1 << 20))
        e = refused(read_volume, p, {"level_set": True}, max_voxels=10 ** 6, exc=LimitError)
        assert e.field == "archive"
    elif kind == "header":  # a small member whose npy header promises a huge array
        with zipfile.ZipFile(p, "w") as zf:
            zf.writestr("a.npy", npy_header((2048, 2048, 2048)) + bytes(64))
        e = refused(read_volume, p, exc=LimitError)
        assert e.limit == "max_voxels"
    else:  # the directory lies: declares 1000 voxels, the stream inflates to 64 MiB
        hdr = npy_header((10, 10, 10))
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("a.npy", hdr + bytes(1000))
        blob = bytearray(p.read_bytes())
        # swap the honest deflate stream for the bomb, keeping the declared sizes
        with zipfile.ZipFile(p) as zf:
            info = zf.getinfo("a.npy")
        start = info.header_offset + 30 + len(info.filename) + len(info.extra)
        bomb = _bomb_member(n)
        new = blob[:start] + bomb + blob[start + info.compress_size:]
        import struct
        new[info.header_offset + 18:info.header_offset + 22] = struct.pack("<I", len(bomb))
        cd = new.find(b"PK\x01\x02")
        new[cd + 20:cd + 24] = struct.pack("<I", len(bomb))
        eocd = new.rfind(b"PK\x05\x06")
        new[eocd + 16:eocd + 20] = struct.pack("<I", cd)
        p.write_bytes(bytes(new))
        e = refused(read_volume, p, {"threshold": 1, "phase": "above"})
    assert "bomb.npz" in str(e)


class _Marker:
    """Unpickling this creates a file: the test checks that nothing was unpickled."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.path),))


def test_pickled_npy(tmp_path):
    marker = tmp_path / "unpickled"
    obj = np.empty((2, 2, 2), dtype=object)
    obj[...] = _Marker(str(marker))
    p = tmp_path / "evil.npy"
    np.save(p, obj, allow_pickle=True)
    e = refused(read_volume, p, {"threshold": 0, "phase": "above"})
    assert e.field == "dtype" and "evil.npy" in str(e)
    q = tmp_path / "evil.npz"
    np.savez(q, a=obj)
    refused(load_domain, q, {"threshold": 0, "phase": "above"})
    assert not marker.exists()


def test_unsupported_dtypes(tmp_path):
    for name, a in [("c.npy", np.zeros((2, 2, 2), np.complex64)),
                    ("s.npy", np.zeros((2, 2, 2), [("a", "u1"), ("b", "f4")])),
                    ("u.npy", np.zeros((2, 2, 2), "U3"))]:
        np.save(tmp_path / name, a)
        e = refused(peek_volume, tmp_path / name)
        assert e.field == "dtype" and name in str(e)


def test_nan_in_level_set(tmp_path):
    a = np.ones((8, 8, 8), np.float32)
    a[3, 4, 5] = np.nan
    np.save(tmp_path / "ls.npy", a)
    e = refused(load_domain, tmp_path / "ls.npy", {"level_set": True})
    assert e.field == "level_set" and "NaN" in str(e) and "ls.npy" in str(e)


def test_numeric_volume_needs_a_rule(tmp_path):
    np.save(tmp_path / "grey.npy", np.zeros((4, 4, 4), np.uint8))
    e = refused(load_domain, tmp_path / "grey.npy")
    assert e.field == "threshold" and "grey.npy" in str(e)


def _csg(tmp_path, spec) -> pathlib.Path:
    p = tmp_path / "model.json"
    p.write_text(json.dumps(spec))
    return p


def test_unknown_csg_node(tmp_path):
    p = _csg(tmp_path, {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                        "shape": {"union": [{"sphere": {"center": [0, 0, 0], "radius": 1}},
                                            {"blob": {"size": 2}}]}})
    e = refused(load_domain, p)
    assert "model.json" in str(e) and "shape" in e.field and "blob" in str(e)


def test_negative_radius(tmp_path):
    p = _csg(tmp_path, {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                        "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": -0.2}}})
    e = refused(load_domain, p)
    assert e.field.endswith("radius") and "model.json" in str(e)


def test_empty_box(tmp_path):
    p = _csg(tmp_path, {"box": {"min": [0, 0, 0], "max": [1, 0, 1]},
                        "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.2}}})
    e = refused(load_domain, p)
    assert e.field.startswith("box") and "model.json" in str(e)


def test_bad_json_and_unknown_format(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"box": ')
    e = refused(load_domain, p)
    assert "broken.json" in str(e) and "line 1" in str(e)
    q = tmp_path / "scan.xyz"
    q.write_bytes(b"123")
    e = refused(read_volume, q)
    assert e.field == "format" and "scan.xyz" in str(e)


def test_detached_data_file_stays_beside_the_header(tmp_path):
    (tmp_path / "sub").mkdir()
    secret = tmp_path / "secret.raw"
    secret.write_bytes(bytes(8))
    hdr = tmp_path / "sub" / "v.mhd"
    hdr.write_text("NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\n"
                   "ElementDataFile = ../secret.raw\n")
    e = refused(read_volume, hdr)
    assert e.field == "ElementDataFile"
    nhdr = tmp_path / "sub" / "v.nhdr"
    nhdr.write_text("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n"
                    f"data file: {secret}\n")
    e = refused(read_volume, nhdr)
    assert e.field == "data file"


def _bad_inputs(d: pathlib.Path):
    raw = d / "short.raw"
    raw.write_bytes(bytes(1000))
    evil = d / "evil.npy"
    np.save(evil, np.array([[[1]]], dtype=object), allow_pickle=True)
    huge = d / "huge.npy"
    huge.write_bytes(npy_header((4000, 4000, 4000)) + bytes(100))
    cut = d / "cut.npy"  # a header of 40^3 voxels over half of their bytes
    np.save(cut, np.zeros((40, 40, 40), np.uint8))
    os.truncate(cut, cut.stat().st_size // 2)
    bomb = d / "bomb.npz"  # a 200-byte member whose header promises 2048^3 voxels
    with zipfile.ZipFile(bomb, "w") as zf:
        zf.writestr("a.npy", npy_header((2048, 2048, 2048)) + bytes(64))
    box = {"min": [0, 0, 0], "max": [1, 1, 1]}
    node = d / "model.json"
    node.write_text(json.dumps({"box": box, "shape": {"blob": {"size": 2}}}))
    neg = d / "negative.json"
    neg.write_text(json.dumps({"box": box, "shape": {"sphere": {"center": [0.5, 0.5, 0.5],
                                                                "radius": -0.2}}}))
    empty = d / "empty.json"
    empty.write_text(json.dumps({"box": {"min": [0, 0, 0], "max": [1, 0, 1]},
                                 "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.2}}}))
    # (arguments, the file name and the field or word the one line must name)
    return [([str(raw), "--shape", "10", "10", "11", "--dtype", "uint8", "--threshold", "1",
              "--phase", "above"], "short.raw", "1100"),
            ([str(cut), "--threshold", "1", "--phase", "above"], "cut.npy", "data"),
            ([str(huge), "--level-set"], "huge.npy", "max_voxels"),
            ([str(bomb), "--level-set"], "bomb.npz", "max_voxels"),
            ([str(evil), "--threshold", "0", "--phase", "above"], "evil.npy", "dtype"),
            ([str(node)], "model.json", "blob"),
            ([str(neg)], "negative.json", "radius"),
            ([str(empty)], "empty.json", "box")]


def test_cli_one_line_and_nonzero_exit(tmp_path):
    import subprocess
    import sys

    exe = pathlib.Path(sys.executable).parent / "bccmesh"
    if not exe.exists():
        pytest.skip("the bccmesh script is not installed")
    cases = _bad_inputs(tmp_path)
    assert len(cases) == 8  # the eight bad inputs, each through the real script
    procs = [subprocess.Popen([str(exe), "mesh", *args, "-o", str(tmp_path / "out.msh")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for args, _, _ in cases]  # side by side: each run is mostly interpreter start-up
    for (args, name, word), p in zip(cases, procs):
        out, err = p.communicate(timeout=120)
        assert p.returncode != 0, (args, out, err)
        err = err.strip()
        assert "Traceback" not in err and len(err.splitlines()) == 1, err
        assert name in err and word in err, (word, err)
        assert not (tmp_path / "out.msh").exists()


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_corrupt_files_give_one_line_input_errors(tmp_path, fmt):
    """Random byte flips, truncations and insertions (mostly in the header): every outcome is
    either a volume of the promised shape or a one-line InputError naming the file; nothing
    else escapes from the parsers of tifffile, nibabel, pynrrd or zipfile."""
    import logging
    import random

    from test_readers import ORIGIN, SPACING, sample

    rng = random.Random(fmt)
    path, opts = WRITERS[fmt](tmp_path, sample(), SPACING, ORIGIN)
    orig = path.read_bytes()
    logging.getLogger("tifffile").setLevel(logging.CRITICAL)
    for _ in range(40):
        b = bytearray(orig)
        mode = rng.choice(["flip", "truncate", "insert"])
        if mode == "flip":
            for _ in range(rng.randint(1, 8)):
                b[rng.randrange(min(len(b), 600))] = rng.randrange(256)
        elif mode == "truncate":
            b = b[:rng.randrange(len(b))]
        else:
            i = rng.randrange(min(len(b), 600))
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 10)))
        path.write_bytes(bytes(b))
        try:
            v = read_volume(path, opts, max_voxels=10 ** 7)
        except InputError as e:
            assert "\n" not in str(e) and path.name in str(e)
        else:
            assert v.array.size <= 10 ** 7
