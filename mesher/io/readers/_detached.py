"""Detached data files (``.nhdr`` / ``.mhd`` headers naming a raw file beside them)."""
from __future__ import annotations

from pathlib import Path

from ...errors import InputError


def sibling(header_path, name: str, source: str, field: str) -> Path:
    """The data file a header names: a plain file name in the header's own folder. Paths with
    folders (absolute or ``..``) are refused, so a header can never make us read other files."""
    name = str(name).strip()
    if not name or "/" in name or "\\" in name or name in (".", ".."):
        raise InputError(f"the data file must be a plain file name beside the header, not "
                         f"{name!r}", field=field, source=source)
    p = Path(header_path).parent / name
    if not p.is_file():
        raise InputError(f"the data file {name!r} named by the header is missing", field=field,
                         source=source)
    return p
