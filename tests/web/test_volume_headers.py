"""The header facts the page reads from a dropped volume before uploading it, for every
format the API takes: shape, dtype and spacing where the header says them, equal to what the
mesher's own reader (mesher.io) finds; the formats the page does not read are named as read by
the server."""
from __future__ import annotations

import base64
import gzip

import nibabel
import nrrd
import numpy as np
import tifffile

from mesher.io import peek_volume
from service.jobs import VOLUME_SUFFIXES
from tests.web.conftest import KEYS

SHAPE = (5, 6, 7)  # (Z, Y, X)


def drop(page, path) -> None:
    """A real drop event on the drop zone with the file in its DataTransfer."""
    data = base64.b64encode(path.read_bytes()).decode()
    page.evaluate("""([name, b64]) => {
        const bytes = Uint8Array.from(atob(b64), c => c.charCodeAt(0));
        const dt = new DataTransfer();
        dt.items.add(new File([bytes], name));
        const zone = document.querySelector('#drop');
        for (const type of ['dragover', 'drop'])
          zone.dispatchEvent(new DragEvent(type, {dataTransfer: dt, bubbles: true, cancelable: true}));
    }""", [path.name, data])


def volumes(tmp):
    a = (np.arange(np.prod(SHAPE)) % 251).astype(np.uint16).reshape(SHAPE)
    out = {}
    np.save(tmp / "v.npy", a)
    out[".npy"] = (tmp / "v.npy", "uint16", None)
    nrrd.write(str(tmp / "v.nrrd"), a.transpose(2, 1, 0), {"spacings": [0.5, 0.25, 2.0]})
    out[".nrrd"] = (tmp / "v.nrrd", "uint16", [0.5, 0.25, 2.0])
    img = nibabel.Nifti1Image(a.transpose(2, 1, 0).astype(np.int16), np.diag([0.5, 0.25, 2.0, 1]))
    img.header.set_zooms((0.5, 0.25, 2.0))
    nibabel.save(img, str(tmp / "v.nii"))
    out[".nii"] = (tmp / "v.nii", "int16", [0.5, 0.25, 2.0])
    (tmp / "v.nii.gz").write_bytes(gzip.compress((tmp / "v.nii").read_bytes()))
    out[".nii.gz"] = (tmp / "v.nii.gz", "int16", [0.5, 0.25, 2.0])
    for ext in (".mha", ".mhd"):
        hdr = (f"ObjectType = Image\nNDims = 3\nDimSize = {SHAPE[2]} {SHAPE[1]} {SHAPE[0]}\n"
               "ElementSpacing = 0.5 0.25 2\nElementType = MET_USHORT\n"
               "ElementByteOrderMSB = False\n")
        if ext == ".mha":
            (tmp / "v.mha").write_bytes((hdr + "ElementDataFile = LOCAL\n").encode() + a.tobytes())
        else:
            (tmp / "v.raw").write_bytes(a.tobytes())
            (tmp / "v.mhd").write_text(hdr + "ElementDataFile = v.raw\n")
        out[ext] = (tmp / f"v{ext}", "uint16", [0.5, 0.25, 2.0])
    tifffile.imwrite(tmp / "v.tif", a.astype(np.uint8))
    out[".tif"] = (tmp / "v.tif", "uint8", None)
    (tmp / "v.tiff").write_bytes((tmp / "v.tif").read_bytes())
    out[".tiff"] = (tmp / "v.tiff", "uint8", None)
    return out


def test_header_facts_of_every_format(web_stack, offline, tmp_path):
    vols = volumes(tmp_path)
    ctx = offline()
    page = ctx.page()
    page.goto(web_stack.url + "/")
    page.fill("#key", KEYS["alice"])
    page.click("#signin-form button[type=submit]")
    page.wait_for_selector("#who:has-text('alice')")
    read_here = set(vols)
    for suffix in VOLUME_SUFFIXES:
        if suffix in read_here:
            path, dtype, spacing = vols[suffix]
            shape, _ = peek_volume(path)  # the mesher's reader agrees with the file
            assert tuple(shape) == SHAPE
            drop(page, path)
            page.wait_for_selector(f"#file-facts td:has-text('{path.name}')")
            facts = dict(zip(*[iter(page.locator("#file-facts td").all_inner_texts())] * 2))
            assert facts["shape (Z, Y, X)"] == " × ".join(map(str, SHAPE)), (suffix, facts)
            assert facts["dtype"] == dtype, (suffix, facts)
            if spacing:
                assert [float(s) for s in facts["spacing (x, y, z)"].split(",")] == spacing
            # the estimate for the header's shape appears at once
            page.wait_for_selector("#estimate:has-text('voxels')")
        else:  # .raw, .npz, .zip: the server reads them on upload
            p = tmp_path / f"other{suffix}"
            p.write_bytes(b"\0" * 64)
            drop(page, p)
            page.wait_for_selector(f"#file-facts td:has-text('{p.name}')")
            assert "server" in page.inner_text("#file-facts")
    assert ctx.blocked == [] and ctx.errors == []
