"""The real CT scans of tests/data/ct (READMEs there) as the property tests mesh them: the file
under tests/data and its reader options, cropped to a centre cube so that each mesh stays small."""
from __future__ import annotations


def centre_crop(shape_zyx, size: int) -> tuple[int, ...]:
    """The half-open voxel ranges (z0, z1, y0, y1, x0, x1) of the centred size³ cube."""
    return tuple(v for n in shape_zyx for v in ((n - size) // 2, (n - size) // 2 + size))


def ct_scans(crop: int) -> dict[str, tuple[str, dict]]:
    """name -> (path under tests/data, options) of each CT scan, as a crop³ centre crop."""
    return {
        "berea": ("ct/berea_128.tif", {"threshold": 127, "crop": centre_crop((128,) * 3, crop)}),
        "ketton": ("ct/ketton_128x128x128_uint8.raw",
                   {"threshold": 127, "shape": (128, 128, 128), "dtype": "uint8",
                    "crop": centre_crop((128,) * 3, crop)}),
        "fiberform": ("ct/fiberform_100.tif", {"threshold": "otsu", "spacing": (1.3, 1.3, 1.3),
                                               "crop": centre_crop((100,) * 3, crop)}),
        "soil": ("ct/soil_100x128x128.npy", {"threshold": "otsu", "spacing": (1.0, 1.0, 1.5),
                                             "crop": centre_crop((100, 128, 128), crop)}),
    }
