"""Zip archives (``.npz``, zips of TIFF slices) opened safely: the central directory's declared
sizes are checked against the caps before any member is inflated, and members are read through
``zipfile`` streams, which stop at the declared size (so a member that inflates to more than it
declares ends up truncated, never unbounded)."""
from __future__ import annotations

import zipfile
import zlib
from contextlib import contextmanager

from ...errors import InputError, LimitError
from ._base import ReadContext

#: Most members a zip input may list (a stack of 100 000 slices is already absurd).
MAX_MEMBERS = 100_000


@contextmanager
def open_zip(path, ctx: ReadContext):
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as e:
        raise InputError(f"not a readable zip archive ({e})", field="archive",
                         source=ctx.source) from None
    try:
        infos = [i for i in zf.infolist() if not i.is_dir()]
        if len(infos) > MAX_MEMBERS:
            raise LimitError(f"the archive lists {len(infos)} members, more than {MAX_MEMBERS}",
                             limit="max_members", value=len(infos), field="archive",
                             source=ctx.source)
        total = sum(i.file_size for i in infos)
        if total > ctx.max_bytes:
            raise LimitError(f"the archive declares {total} uncompressed bytes, more than the "
                             f"{ctx.max_bytes} that max_voxels = {ctx.max_voxels} allows",
                             limit="max_voxels", value=total, field="archive",
                             source=ctx.source)
        for i in infos:
            if i.flag_bits & 0x1:
                raise InputError(f"member {i.filename!r} is encrypted", field="archive",
                                 source=ctx.source)
        yield zf, infos
    except (zipfile.BadZipFile, zlib.error, EOFError) as e:
        raise InputError(f"corrupt zip archive ({e})", field="archive",
                         source=ctx.source) from None
    finally:
        zf.close()


def member_bytes(zf: zipfile.ZipFile, info: zipfile.ZipInfo, ctx: ReadContext) -> bytes:
    """A whole (small) member, read with a cap of its declared size."""
    with zf.open(info) as fh:
        data = fh.read(info.file_size + 1)
    if len(data) != info.file_size:
        raise InputError(f"member {info.filename!r} does not hold its declared "
                         f"{info.file_size} bytes", field="archive", source=ctx.source)
    return data
