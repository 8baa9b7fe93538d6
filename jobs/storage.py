"""Job storage: one folder per job, ``{STORAGE_DIR}/jobs/{id}/``, shared by API and workers.

Every file is written through ``mesher.atomic`` (a temporary sibling renamed into place), so a
reader never sees a half-written file. Uploads are streamed through its ``AtomicWriter`` chunk by
chunk.
"""
from __future__ import annotations

import errno
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import Optional

from mesher.atomic import AtomicWriter

JOB_ID = re.compile(r"^[0-9a-f]{32}$")

#: Errors of a storage that cannot take more files, whatever the request: a 507 at submit, error
#: class ``storage`` for a job whose output does not fit.
_TROUBLE = {errno.ENOSPC: "is full", errno.EDQUOT: "is over its quota",
            errno.EROFS: "is read-only", errno.EIO: "fails (I/O error)"}


#: Free bytes below which a failed write is put down to a full storage.
_FULL_BELOW_BYTES = 1 << 20


def storage_trouble(err: OSError, folder: Optional[Path] = None) -> Optional[str]:
    """What is wrong with the storage ("is full", "is read-only"...), or None for other errors.
    Some writers report a short write without an errno (numpy's ``tofile``): then the state of
    ``folder``'s file system decides."""
    why = _TROUBLE.get(err.errno)
    if why is None and err.errno is None and folder is not None:
        try:
            st = os.statvfs(folder)
        except OSError:
            return None
        if st.f_flag & os.ST_RDONLY:
            return "is read-only"
        if st.f_bavail * st.f_frsize < _FULL_BELOW_BYTES:
            return "is full"
    return why


def new_job_id() -> str:
    return uuid.uuid4().hex


class Storage:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.jobs = self.root / "jobs"

    def ensure(self) -> None:
        self.jobs.mkdir(parents=True, exist_ok=True)

    def job_dir(self, job_id: str) -> Path:
        if not JOB_ID.match(job_id):
            raise ValueError("not a job id")
        return self.jobs / job_id

    def create_job_dir(self, job_id: str) -> Path:
        p = self.job_dir(job_id)
        p.mkdir(parents=True, exist_ok=False)
        return p

    def path(self, job_id: str, name: str) -> Path:
        if "/" in name or name.startswith("."):
            raise ValueError("not a job file name")
        return self.job_dir(job_id) / name

    def writer(self, job_id: str, name: str) -> AtomicWriter:
        """A writer into an existing job folder (never recreates a deleted one: a canceled job
        whose folder is gone makes late writes fail instead of leaving files behind)."""
        return AtomicWriter(self.path(job_id, name))

    def write_bytes(self, job_id: str, name: str, data: bytes) -> Path:
        with self.writer(job_id, name) as w:
            w.write(data)
        return self.path(job_id, name)

    def exists(self, job_id: str, name: str) -> bool:
        return self.path(job_id, name).is_file()

    def delete(self, job_id: str) -> None:
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)

    def usable(self) -> bool:
        """Readiness: the jobs folder exists and a file can be written, renamed and removed."""
        try:
            self.ensure()
            probe = AtomicWriter(self.jobs / f".ready-{uuid.uuid4().hex[:8]}")
            probe.write(b"ok")
            p = probe.commit()
            p.unlink()
            return True
        except OSError:
            return False
