"""Job submission, cancellation and presentation: the rules behind the routes.

A submission is read from the request stream with the byte cap enforced while reading (JSON
bodies and multipart uploads, chunked ones too); an upload's file part goes straight to a
temporary file in the job's folder. Inputs are checked before queuing with the mesher's pure
Python models: options (``MeshOptions``), the CSG grammar (``mesher.csg``) and the volume header
(``mesher.io.peek_volume``); nothing here imports the core.
"""
from __future__ import annotations

import asyncio
import functools
import hashlib
import json
import logging
import math
import multiprocessing as mp
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import AsyncIterator, Optional

import anyio
import redis
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect, Request

from mesher.atomic import AtomicWriter
from mesher.errors import InputError, LimitError
from mesher.options import MeshOptions, OptionsError, validate_options

from jobs import defaults as d
from jobs import queue as rq_queue
from jobs import records
from jobs.records import JobRecord
from jobs.settings import Settings
from jobs.storage import Storage, new_job_id

from . import limits, problems

log = logging.getLogger("bccmesh.service")

VOLUME_SUFFIXES = (".nii.gz", ".npy", ".npz", ".raw", ".tif", ".tiff", ".nrrd", ".nii", ".mha",
                   ".mhd", ".zip")


# --- reading bodies with the cap ----------------------------------------------------------------

def _check_length_header(request: Request, cap: int) -> None:
    cl = request.headers.get("content-length")
    if cl is not None and cl.isdigit() and int(cl) > cap:
        raise problems.too_large("MAX_UPLOAD_BYTES", cap,
                                 f"the request body ({int(cl)} bytes) exceeds MAX_UPLOAD_BYTES = {cap}")


async def _capped_stream(request: Request, cap: int, idle_s: float) -> AsyncIterator[bytes]:
    """The body in pieces of about UPLOAD_CHUNK_BYTES (fewer hand-offs to the threads that
    parse and write it); stops with 413 as soon as more than ``cap`` bytes arrived and with 408
    when the client sends nothing for ``idle_s`` seconds."""
    _check_length_header(request, cap)
    n = 0
    buf = bytearray()
    chunks = request.stream().__aiter__()
    try:
        while True:
            try:
                with anyio.fail_after(idle_s):
                    chunk = await chunks.__anext__()
            except StopAsyncIteration:
                break
            except TimeoutError:
                raise problems.timed_out(f"the request body paused for more than {idle_s:g} s")
            n += len(chunk)
            if n > cap:
                raise problems.too_large(
                    "MAX_UPLOAD_BYTES", cap,
                    f"the request body exceeds MAX_UPLOAD_BYTES = {cap} bytes")
            buf += chunk
            if len(buf) >= d.UPLOAD_CHUNK_BYTES:
                yield bytes(buf)
                buf.clear()
    except ClientDisconnect:
        raise problems.Problem(400, "incomplete-body", "Bad request",
                               "the client closed the connection before the body was complete")
    if buf:
        yield bytes(buf)


@dataclass
class Upload:
    options_text: Optional[str]
    formats_text: Optional[str]    # the `formats` part (a JSON list), if sent
    file_name: Optional[str]       # client's file name
    stored_as: Optional[str]       # file name in the job folder
    size: int
    content_sha256: str            # of the parts' names, file names and contents (idempotency)


def _suffix(name: str) -> str:
    low = name.lower()
    for s in VOLUME_SUFFIXES:
        if low.endswith(s):
            return s
    raise problems.invalid(
        f"volume: unsupported file name {name!r}; the format follows the extension, one of "
        + ", ".join(VOLUME_SUFFIXES), field="volume")


class MultipartReader:
    """A streaming multipart parser fed piece by piece (in a worker thread: parsing and disk
    writes stay off the event loop): the ``volume`` part goes to ``input<suffix>`` in the job
    folder (through a temporary name), the ``options`` and ``formats`` parts (small) into
    memory. Each part is hashed on its own, so that a retried request with another boundary has
    the same digest."""

    def __init__(self, boundary: bytes, storage: Storage, job_id: str):
        self.storage, self.job_id = storage, job_id
        self.name: Optional[str] = None
        self.hname, self.hval, self.disp = b"", b"", b""
        self.writer: Optional[AtomicWriter] = None
        self.buf: Optional[bytearray] = None
        self.options: Optional[str] = None
        self.formats: Optional[str] = None
        self.file: Optional[str] = None
        self.stored: Optional[str] = None
        self.size = 0
        self.ended = False
        self.part_sha = None
        self.part_key = b""
        self.digests: list[bytes] = []
        self.parser = MultipartParser(boundary, {
            "on_part_begin": self._part_begin, "on_part_data": self._part_data,
            "on_part_end": self._part_end, "on_header_field": self._header_field,
            "on_header_value": self._header_value, "on_header_end": self._header_end,
            "on_headers_finished": self._headers_finished, "on_end": self._end})

    def _part_begin(self):
        self.name, self.disp, self.writer, self.buf = None, b"", None, None

    def _header_field(self, data, start, end):
        self.hname += data[start:end]

    def _header_value(self, data, start, end):
        self.hval += data[start:end]

    def _header_end(self):
        if self.hname.lower() == b"content-disposition":
            self.disp = self.hval
        self.hname, self.hval = b"", b""

    def _headers_finished(self):
        _, opts = parse_options_header(self.disp)
        name = opts.get(b"name", b"").decode("utf-8", "replace")
        fname = opts.get(b"filename", b"").decode("utf-8", "replace")
        self.name = name
        self.part_sha = hashlib.sha256()
        self.part_key = json.dumps([name, Path(fname).name if fname else None]).encode()
        if name == "volume":
            if self.file is not None:
                raise problems.invalid("more than one volume part", field="volume")
            if not fname:
                raise problems.invalid("the volume part needs a file name (its extension names "
                                       "the format)", field="volume")
            stored = "input" + _suffix(Path(fname).name)
            self.file, self.stored = Path(fname).name, stored
            self.writer = self.storage.writer(self.job_id, stored)
        elif name in ("options", "formats"):
            self.buf = bytearray()
        else:
            raise problems.invalid(f"unknown form part {name!r}; expected volume, options and "
                                   "formats", field=name or "multipart")

    def _part_data(self, data, start, end):
        piece = data[start:end]
        self.part_sha.update(piece)
        if self.writer is not None:
            self.writer.write(piece)
            self.size += end - start
        elif self.buf is not None:
            self.buf += piece
            if len(self.buf) > d.MAX_OPTIONS_BYTES:
                raise problems.too_large("MAX_OPTIONS_BYTES", d.MAX_OPTIONS_BYTES,
                                         f"the {self.name} part exceeds {d.MAX_OPTIONS_BYTES} "
                                         "bytes")

    def _part_end(self):
        if self.part_sha is not None:
            self.digests.append(self.part_key + b"\0" + self.part_sha.hexdigest().encode())
            self.part_sha = None
        if self.writer is not None:
            self.writer.commit()
            self.writer = None
        elif self.buf is not None:
            text = bytes(self.buf).decode("utf-8", "replace")
            setattr(self, self.name, text)  # options or formats
            self.buf = None

    def _end(self):
        self.ended = True

    def write(self, piece: bytes) -> None:
        try:
            self.parser.write(piece)
        except (problems.Problem, OSError):  # ours, and the storage's (507)
            raise
        except Exception as e:  # the multipart library's parse errors
            raise problems.invalid(f"malformed multipart body ({type(e).__name__})",
                                   field="multipart") from None

    def finish(self) -> Upload:
        try:
            self.parser.finalize()
        except Exception as e:
            raise problems.invalid(f"malformed multipart body ({type(e).__name__})",
                                   field="multipart") from None
        if not self.ended:
            raise problems.invalid("the multipart body ends before its closing boundary (an "
                                   "interrupted upload?)", field="multipart")
        if self.file is None or not self.storage.exists(self.job_id, self.stored):
            raise problems.invalid("a volume upload needs a `volume` file part", field="volume")
        digest = hashlib.sha256(b"\n".join(sorted(self.digests))).hexdigest()
        return Upload(self.options, self.formats, self.file, self.stored, self.size, digest)

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.abort()
            self.writer = None


def multipart_boundary(request: Request) -> bytes:
    _, params = parse_options_header(request.headers.get("content-type", ""))
    boundary = params.get(b"boundary")
    if not boundary:
        raise problems.invalid("multipart body without a boundary", field="content-type")
    return boundary


# --- validation ---------------------------------------------------------------------------------

def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):  # 1e999: a JSON number, but no double (and no JSON once stored)
        raise ValueError(f"{text[:40]} is beyond the range of finite numbers")
    return x


def loads(text, field: str):
    """Strict JSON: no NaN/Infinity, no number that overflows to infinity, bounded nesting;
    errors are 422 naming ``field``."""
    try:
        return json.loads(text, parse_constant=_no_constant, parse_float=_finite_float)
    except json.JSONDecodeError as e:
        raise problems.invalid(f"{field}: not valid JSON: {e.msg} at line {e.lineno} column "
                               f"{e.colno}", field=field) from None
    except UnicodeDecodeError:
        raise problems.invalid(f"{field}: not valid JSON: not UTF-8", field=field) from None
    except RecursionError:
        raise problems.invalid(f"{field}: JSON nested too deeply", field=field) from None
    except ValueError as e:
        raise problems.invalid(f"{field}: not valid JSON: {e}", field=field) from None


def parse_options(raw) -> MeshOptions:
    if raw is None:
        return MeshOptions()
    if isinstance(raw, str):
        raw = loads(raw, "options") if raw.strip() else {}
    if not isinstance(raw, dict):
        raise problems.invalid("options: must be a JSON object", field="options")
    try:
        return validate_options(raw)
    except OptionsError as e:
        raise problems.validation_problem(e.errors, prefix="options") from None


def parse_formats(raw) -> list[str]:
    """The download formats a submission asks for (a JSON list of keys of MESH_FILES; None when
    absent: DEFAULT_MESH_FORMATS), with the other downloads of their writers (``job_formats``).
    Anything else is a 422 naming ``formats``."""
    if raw is None:
        return d.job_formats()
    known = ", ".join(d.MESH_FILES)
    if not isinstance(raw, list) or not raw or not all(isinstance(f, str) for f in raw):
        raise problems.invalid(f"formats: must be a non-empty JSON list of format names such as "
                               f'["msh", "foam"], of {known}', field="formats")
    unknown = [f for f in raw if f not in d.MESH_FILES]
    if unknown:
        raise problems.invalid(f"formats: unknown format {unknown[0][:40]!r}; the formats are "
                               f"{known}", field="formats")
    return d.job_formats(raw)


def parse_formats_part(text: Optional[str]) -> list[str]:
    """The ``formats`` part of an upload: a JSON list, as the JSON body's ``formats``; absent or
    empty: the default formats."""
    if text is None or not text.strip():
        return d.job_formats()
    try:
        raw = loads(text, "formats")
    except problems.Problem:
        raw = text  # `msh,foam`: refused below with what the part must hold
    return parse_formats(raw)


def parse_csg(spec) -> tuple[list[float], dict]:
    """Validates the spec with mesher.csg; returns the box extent (x, y, z) and the spec."""
    from mesher.csg import parse_spec
    try:
        if isinstance(spec, dict) and "materials" in spec:  # objects in priority order
            from mesher.csg_materials import CsgMaterialsDomain
            lo, hi = CsgMaterialsDomain(spec).box
        else:
            lo, hi = _box_of(parse_spec(spec))
    except InputError as e:
        field = problems.bounded_field("csg" + ("." + e.field if e.field else ""))
        raise problems.invalid(f"{field}: {e.detail}", field=field) from None
    except (ValueError, TypeError, ArithmeticError, RecursionError) as e:
        raise problems.invalid(f"csg: not a valid CSG spec ({type(e).__name__})",
                               field="csg") from None
    extent = [h - l for l, h in zip(lo, hi)]
    if not all(math.isfinite(x) and x > 0 for x in extent):
        raise problems.invalid("csg.box: the domain box must have a positive, finite extent",
                               field="csg.box")
    return extent, spec


def _box_of(parsed) -> tuple[tuple, tuple]:
    box = parsed.box
    lo = getattr(box, "min", None) or getattr(box, "lo", None)
    hi = getattr(box, "max", None) or getattr(box, "hi", None)
    return tuple(float(x) for x in lo), tuple(float(x) for x in hi)


def peek_volume(path: Path, opts: MeshOptions, settings: Settings, name: str) -> tuple[int, ...]:
    """The volume header: 422 for a file that is not a volume, 413 over MAX_VOXELS."""
    from mesher.io import peek_volume as _peek
    if opts.shape is not None and name.lower().endswith(".raw"):
        # exact integers: a product that overflows a 64-bit count must not pass as small
        voxels = math.prod(int(s) for s in opts.shape)
        if voxels > settings.max_voxels:
            raise problems.too_large(
                "MAX_VOXELS", settings.max_voxels,
                f"options.shape {tuple(opts.shape)} gives {voxels} voxels, over MAX_VOXELS = "
                f"{settings.max_voxels}")
    try:
        shape, _dtype = _peek(path, opts, max_voxels=settings.max_voxels)
    except LimitError as e:
        limit = "MAX_VOXELS" if "voxel" in str(e.limit).lower() else str(e.limit)
        value = settings.max_voxels if limit == "MAX_VOXELS" else e.value
        raise problems.too_large(limit, value, f"{_strip(str(e.detail), path, name)} "
                                 f"(MAX_VOXELS = {settings.max_voxels})") from None
    except InputError as e:
        raise problems.invalid(f"volume: {name}: {_strip(e.detail, path, name)}",
                               field="volume") from None
    except Exception as e:  # whatever a reader trips over in a file is the file's problem
        log.info("peek of %s failed: %s", name, type(e).__name__)
        raise problems.invalid(f"volume: {name} is not a readable volume "
                               f"({type(e).__name__})", field="volume") from None
    voxels = math.prod(int(s) for s in shape)
    if voxels > settings.max_voxels:
        raise problems.too_large(
            "MAX_VOXELS", settings.max_voxels,
            f"the volume has {voxels} voxels {tuple(int(s) for s in shape)}, over MAX_VOXELS = "
            f"{settings.max_voxels}")
    if len(shape) < 3 or voxels == 0:
        raise problems.invalid(f"volume: {name} has no voxels (shape {tuple(shape)})",
                               field="volume")
    from mesher.io import check_rule_applies
    try:  # the inside rule follows from the dtype: refuse now what the worker would refuse
        check_rule_applies(_dtype, opts, name)
    except InputError as e:
        field = f"options.{e.field}" if e.field else "options"
        raise problems.invalid(f"{field}: {name}: {e.detail}", field=field) from None
    return tuple(int(s) for s in shape)


def _strip(msg: str, path: Path, name: str) -> str:
    """Never show a server path: the stored file's path becomes the client's file name."""
    return str(msg).replace(str(path), name).replace(str(path.parent) + "/", "")


def check_tets(estimate: int, opts: MeshOptions, cap: int) -> int:
    """413 over MAX_TETS (``cap``) or the job's own max_tets; returns the job's tet guard."""
    if estimate > cap:
        raise problems.too_large(
            "MAX_TETS", cap, f"the options would give about {estimate} tets, over MAX_TETS = {cap}"
            "; raise h_max/h_min/h_surface or mesh a smaller box")
    if opts.max_tets is not None and estimate > opts.max_tets:
        raise problems.too_large(
            "max_tets", opts.max_tets, f"the options would give about {estimate} tets, over the "
            f"job's own max_tets = {opts.max_tets}")
    return min(cap, opts.max_tets or cap)


# --- idempotency --------------------------------------------------------------------------------

def _idem_key(owner: str, key: str) -> str:
    return f"{records.PREFIX}:idem:{owner}:{hashlib.sha256(key.encode()).hexdigest()}"


def idempotency_known(r: redis.Redis, owner: str, key: str) -> bool:
    return bool(r.exists(_idem_key(owner, key)))


def idempotent_lookup(r: redis.Redis, owner: str, key: str, body_sha: str) -> Optional[str]:
    """The job id a previous request with this key created, if its content was the same; 422
    when the key was used with another content."""
    v = r.get(_idem_key(owner, key))
    if v is None:
        return None
    sha, _, job_id = v.decode().partition(":")
    if sha != body_sha:
        raise problems.invalid("Idempotency-Key was already used with another request body",
                               field="Idempotency-Key")
    return job_id


def idempotent_claim(r: redis.Redis, owner: str, key: str, body_sha: str, job_id: str,
                     ttl_s: int) -> Optional[str]:
    """Claims the key for job_id; if another request claimed it first, returns its job id."""
    if r.set(_idem_key(owner, key), f"{body_sha}:{job_id}", nx=True, ex=ttl_s):
        return None
    return idempotent_lookup(r, owner, key, body_sha)


def forget_idempotency(r: redis.Redis, owner: str, key: str) -> None:
    r.delete(_idem_key(owner, key))


# --- JSON submissions: parsed off the event loop ------------------------------------------------

def csg_from_body(body_path: str, input_path: str,
                  max_tets: int) -> tuple[MeshOptions, list[float], list[str]]:
    """Reads a JSON submission ``{csg, options, formats}`` from ``body_path``, validates it (the
    tet estimate too, before a large spec is written again) and writes the CSG spec to
    ``input_path``. Runs in a thread, or for large bodies in the helper process (its Problems
    and OSErrors travel back)."""
    doc = loads(Path(body_path).read_bytes(), "body")
    if not isinstance(doc, dict):
        raise problems.invalid("body: must be a JSON object {csg, options, formats}",
                               field="body")
    unknown = sorted(set(doc) - {"csg", "options", "formats"})
    if unknown:
        raise problems.invalid(f"{unknown[0]}: is not a known field (expected csg, options, "
                               "formats)", field=unknown[0])
    if "csg" not in doc:
        raise problems.invalid("csg: is required (volumes are sent as multipart/form-data)",
                               field="csg")
    raw_opts = doc.get("options") or {}
    n_opts = len(json.dumps(raw_opts, separators=(",", ":")))
    if n_opts > d.MAX_OPTIONS_BYTES:
        raise problems.too_large("MAX_OPTIONS_BYTES", d.MAX_OPTIONS_BYTES,
                                 f"the options take {n_opts} bytes, over MAX_OPTIONS_BYTES = "
                                 f"{d.MAX_OPTIONS_BYTES}")
    opts = parse_options(raw_opts)
    materials = isinstance(doc["csg"], dict) and "materials" in doc["csg"]
    if opts.labelled != materials:
        raise problems.invalid("options.material: all or a list of ids meshes a labelled volume "
                               "or a CSG spec of materials; a spec of materials needs one of them",
                               field="options.material")
    formats = parse_formats(doc["formats"]) if "formats" in doc else d.job_formats()
    extent, spec = parse_csg(doc["csg"])
    check_tets(_estimate("csg", extent, opts, None), opts, max_tets)
    with AtomicWriter(Path(input_path)) as w:
        w.write(json.dumps(spec, separators=(",", ":")).encode())
    return opts, extent, formats


_helper: Optional[ProcessPoolExecutor] = None
_helper_lock = threading.Lock()


def _helper_pool() -> ProcessPoolExecutor:
    global _helper
    with _helper_lock:
        if _helper is None:
            # spawn, not fork: the API process has threads (Redis, the reaper, the thread pool)
            _helper = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
        return _helper


def stop_helper() -> None:
    """Ends the parsing helper process (the app's shutdown)."""
    global _helper
    with _helper_lock:
        if _helper is not None:
            _helper.shutdown(wait=False, cancel_futures=True)
            _helper = None


def _estimate(kind: str, extent, opts: MeshOptions, voxel: Optional[float]) -> int:
    factor = d.SURFACE_FACTOR_CSG if kind == "csg" else d.SURFACE_FACTOR_VOLUME
    return limits.estimate_tets(extent, opts, voxel=voxel, surface_factor=factor)


async def _parse_json_body(body_path: Path, input_path: Path, size: int, max_tets: int):
    args = (csg_from_body, str(body_path), str(input_path), max_tets)
    if size <= d.PARSE_IN_PROCESS_BYTES:
        return await anyio.to_thread.run_sync(*args)
    try:
        fut = _helper_pool().submit(*args)
        return await asyncio.wrap_future(fut)
    except BrokenProcessPool:  # the helper died (e.g. killed for memory): a new one next time
        stop_helper()
        raise


# --- the submission ------------------------------------------------------------------------------

def _run(fn, *args):
    """Blocking work (Redis, disk) in the thread pool: a slow Redis or disk never stalls the loop."""
    return anyio.to_thread.run_sync(fn, *args)


async def submit(request: Request, owner: str, settings: Settings, r: redis.Redis,
                 storage: Storage) -> tuple[JobRecord, bool]:
    """Reads, validates and queues a submission. Returns (record, created).

    A job slot of the owner is reserved before the body is read (atomically, limits.reserve_slot)
    and released once the record holds it, or the submission failed. A storage that cannot take
    the files is a 507."""
    idem = request.headers.get("idempotency-key")
    if idem is not None and not (0 < len(idem) <= 255):
        raise problems.invalid("Idempotency-Key must have 1 to 255 characters",
                               field="Idempotency-Key")
    ctype, _ = parse_options_header(request.headers.get("content-type", ""))
    ctype = ctype.decode().lower() if isinstance(ctype, bytes) else str(ctype).lower()
    if ctype not in ("application/json", "multipart/form-data"):
        raise problems.Problem(
            415, "unsupported-media-type", "Unsupported media type",
            "send application/json ({csg, options, formats}) or multipart/form-data (volume, "
            "options, formats)",
            field="content-type")
    boundary = multipart_boundary(request) if ctype == "multipart/form-data" else None
    job_id = new_job_id()
    limit = settings.max_active_jobs_per_owner
    slot = {"held": False}

    async def reserve() -> None:
        if not await _run(limits.reserve_slot, r, owner, job_id, limit):
            raise problems.too_many_jobs(limit)
        slot["held"] = True

    created = False
    _in_flight.add(job_id)
    try:
        # a retry of an idempotent request must not be refused for the slot its first try holds
        if idem is None or not await _run(idempotency_known, r, owner, idem):
            await reserve()
        try:
            await _run(_make_job_dir, storage, job_id)
            (kind, opts, formats, extent, voxel, input_name, input_file,
             body_sha) = await _read_submission(
                request, ctype, boundary, settings, r, storage, owner, job_id, slot)
        except OSError as e:
            raise problems.storage_failed(e) from None
        if idem is not None:
            existing = await _run(idempotent_lookup, r, owner, idem, body_sha)
            if existing is not None:
                rec = await _run(records.get, r, existing)
                if rec is not None:
                    return rec, False
                await _run(forget_idempotency, r, owner, idem)  # its job was removed
        estimate = _estimate(kind, extent, opts, voxel)
        max_tets = check_tets(estimate, opts, settings.max_tets)
        if not slot["held"]:
            await reserve()
        if idem is not None:
            ttl = int(min(d.IDEMPOTENCY_HOURS, settings.retention_hours) * 3600)
            other = await _run(idempotent_claim, r, owner, idem, body_sha, job_id, ttl)
            if other is not None:
                rec = await _run(records.get, r, other)
                if rec is None:
                    raise problems.conflict("a request with this Idempotency-Key is in progress")
                return rec, False
        stored_opts = opts.model_dump(mode="json", exclude_unset=True)
        stored_opts["max_tets"] = max_tets
        rec = JobRecord(id=job_id, owner=owner, options=stored_opts, input_kind=kind,
                        input_name=input_name, input_file=input_file, estimated_tets=estimate,
                        timeout_s=limits.timeout_for(estimate, settings.job_timeout_s),
                        body_sha256=body_sha, formats=formats)
        await _run(_record_and_enqueue, r, rec, settings)
        created = True
        return rec, True
    finally:
        # in a pool whose threads the interpreter waits for at exit: a request the server drops
        # at shutdown (cancelled) still leaves no folder and no reserved slot behind
        cleanup = _cleanup_pool.submit(_end_submission, r, storage, owner, job_id, slot["held"],
                                       created)
        try:
            with anyio.CancelScope(shield=True):
                await asyncio.wrap_future(cleanup)
        finally:
            _in_flight.discard(job_id)


_cleanup_pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="bccmesh-submit-cleanup")
#: job ids of the submissions being read or validated (the shutdown waits for their clean-up)
_in_flight: set[str] = set()


async def drain_submissions(timeout_s: float = 10.0) -> None:
    """At shutdown, after the server cancelled the requests still in flight: waits until their
    clean-up (folder, reserved slot) is done, before Redis is closed."""
    with anyio.move_on_after(timeout_s):
        while _in_flight:
            await asyncio.sleep(0.02)


def _make_job_dir(storage: Storage, job_id: str) -> None:
    storage.ensure()
    storage.create_job_dir(job_id)


def _record_and_enqueue(r: redis.Redis, rec: JobRecord, settings: Settings) -> None:
    records.create(r, rec)
    try:
        rq_queue.enqueue(r, rec.id, timeout_s=rec.timeout_s, result_ttl_s=settings.result_ttl_s,
                         failure_ttl_s=settings.failure_ttl_s, name=settings.queue_name)
    except BaseException:
        records.delete(r, rec.id, rec.owner)
        raise


def _end_submission(r: redis.Redis, storage: Storage, owner: str, job_id: str, held: bool,
                    created: bool) -> None:
    if not created:
        storage.delete(job_id)
    if held:
        try:
            limits.release_slot(r, owner, job_id)
        except redis.RedisError:  # it expires on its own
            log.warning("could not release the job slot of %s", job_id)


async def _read_submission(request: Request, ctype: str, boundary: Optional[bytes],
                           settings: Settings, r: redis.Redis, storage: Storage, owner: str,
                           job_id: str, slot: dict):
    """Streams the body into the job folder and validates it. Returns (kind, options, download
    formats, extent, voxel size, input name, input file, content digest)."""
    cap, idle = settings.max_upload_bytes, settings.body_idle_timeout_s
    renew_every = d.SLOT_RESERVATION_TTL_S / 4
    last_renew = time.monotonic()

    async def keep_slot() -> None:
        nonlocal last_renew
        if slot["held"] and time.monotonic() - last_renew > renew_every:
            last_renew = time.monotonic()
            await _run(limits.renew_slot, r, owner, job_id)

    if ctype == "application/json":
        sha = hashlib.sha256()
        writer = await _run(storage.writer, job_id, "body.json")
        try:
            async for piece in _capped_stream(request, cap, idle):
                await _run(_hash_and_write, sha, writer, piece)
                await keep_slot()
            body = await _run(writer.commit)
        except BaseException:
            writer.abort()
            raise
        opts, extent, formats = await _parse_json_body(body, storage.path(job_id, "input.json"),
                                                       writer.size, settings.max_tets)
        await _run(body.unlink)
        return "csg", opts, formats, extent, None, "csg.json", "input.json", sha.hexdigest()

    reader = MultipartReader(boundary, storage, job_id)
    try:
        async for piece in _capped_stream(request, cap, idle):
            await _run(reader.write, piece)
            await keep_slot()
        up = await _run(reader.finish)
    finally:
        reader.abort()
    opts = await _run(parse_options, up.options_text)
    formats = parse_formats_part(up.formats_text)
    shape = await _run(peek_volume, storage.path(job_id, up.stored_as), opts, settings,
                       up.file_name)
    extent, voxel = limits.volume_extent(shape, opts)
    if not all(x > 0 for x in extent):
        raise problems.invalid("options.crop: the crop leaves no voxel", field="options.crop")
    return ("volume", opts, formats, extent, voxel, up.file_name, up.stored_as,
            up.content_sha256)


def _hash_and_write(sha, writer: AtomicWriter, piece: bytes) -> None:
    sha.update(piece)
    writer.write(piece)


# --- cancel / delete ----------------------------------------------------------------------------

def cancel_or_delete(r: redis.Redis, storage: Storage, rec: JobRecord) -> Optional[JobRecord]:
    """Cancels an unfinished job (its work horse is stopped) and deletes its files; returns the
    canceled record. A finished job is removed with its files; returns None."""
    if rec.active:
        err = records.problem("canceled", "Canceled", "the job was canceled by its owner", 409)
        old = records.transition(r, rec.id, records.CANCELED, only_from=records.ACTIVE,
                                 owner=rec.owner, finished_at=records.now_iso(), error=err)
        if old is not None:
            rq_queue.stop(r, rec.id)
            storage.delete(rec.id)
            return records.get(r, rec.id)
        rec = records.get(r, rec.id) or rec  # finished meanwhile
        if rec.active:
            return rec
    storage.delete(rec.id)
    records.delete(r, rec.id, rec.owner)
    return None


# --- presentation -------------------------------------------------------------------------------

@functools.lru_cache(maxsize=256)
def _download_formats(requested: Optional[tuple]) -> tuple:
    """``jobs.defaults.job_formats``, once per distinct request (every job of the list of 100
    asks it; there are few distinct requests)."""
    return tuple(d.job_formats(requested))


def public(rec: JobRecord, storage: Storage, base: str = "", with_stats: bool = True) -> dict:
    stats = None
    if with_stats and rec.status == records.SUCCEEDED:
        try:
            stats = json.loads(storage.path(rec.id, d.STATS_FILE).read_text())
        except (OSError, ValueError):
            stats = None
    me = f"{base}/v1/jobs/{rec.id}"
    formats = list(_download_formats(None if rec.formats is None else tuple(rec.formats)))
    return {
        "id": rec.id, "status": rec.status,
        "progress": {"stage": rec.progress_stage, "fraction": rec.progress_fraction},
        "created_at": rec.created_at, "started_at": rec.started_at,
        "finished_at": rec.finished_at, "options": rec.options,
        "input": {"kind": rec.input_kind, "name": rec.input_name},
        "estimated_tets": rec.estimated_tets, "attempts": rec.attempts,
        "error": rec.error, "stats": stats,
        "formats": formats,
        "links": {"self": me,
                  "mesh": {f: f"{me}/mesh?format={f}" for f in formats},
                  "stats": f"{me}/stats"},
    }
