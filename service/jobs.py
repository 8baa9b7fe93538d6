"""Job submission, cancellation and presentation: the rules behind the routes.

A submission is read from the request stream with the byte cap enforced while reading (JSON
bodies and multipart uploads, chunked ones too); an upload's file part goes straight to a
temporary file in the job's folder. Inputs are checked before queuing with the mesher's pure
Python models: options (``MeshOptions``), the CSG grammar (``mesher.csg``) and the volume header
(``mesher.io.peek_volume``); nothing here imports the core.
"""
from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import AsyncIterator, Optional

import anyio
import redis
from pydantic import ValidationError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect, Request

from mesher.errors import InputError, LimitError
from mesher.options import MeshOptions
from worker import queue as rq_queue
from worker import records
from worker.records import JobRecord

from . import defaults as d
from . import limits, problems
from .settings import Settings
from .storage import AtomicWriter, Storage, new_job_id

log = logging.getLogger("bccmesh.service")

VOLUME_SUFFIXES = (".nii.gz", ".npy", ".npz", ".raw", ".tif", ".tiff", ".nrrd", ".nii", ".mha",
                   ".mhd", ".zip")


# --- reading bodies with the cap ----------------------------------------------------------------

def _check_length_header(request: Request, cap: int) -> None:
    cl = request.headers.get("content-length")
    if cl is not None and cl.isdigit() and int(cl) > cap:
        raise problems.too_large("MAX_UPLOAD_BYTES", cap,
                                 f"the request body ({int(cl)} bytes) exceeds MAX_UPLOAD_BYTES = {cap}")


async def _capped_stream(request: Request, cap: int, sha) -> AsyncIterator[bytes]:
    """The body chunk by chunk; stops with 413 as soon as more than ``cap`` bytes arrived."""
    _check_length_header(request, cap)
    n = 0
    try:
        async for chunk in request.stream():
            n += len(chunk)
            if n > cap:
                raise problems.too_large(
                    "MAX_UPLOAD_BYTES", cap,
                    f"the request body exceeds MAX_UPLOAD_BYTES = {cap} bytes")
            sha.update(chunk)
            yield chunk
    except ClientDisconnect:
        raise problems.Problem(400, "incomplete-body", "Bad request",
                               "the client closed the connection before the body was complete")


@dataclass
class Upload:
    options_text: Optional[str]
    file_name: Optional[str]       # client's file name
    stored_as: Optional[str]       # file name in the job folder
    size: int


def _suffix(name: str) -> str:
    low = name.lower()
    for s in VOLUME_SUFFIXES:
        if low.endswith(s):
            return s
    raise problems.invalid(
        f"volume: unsupported file name {name!r}; the format follows the extension, one of "
        + ", ".join(VOLUME_SUFFIXES), field="volume")


async def read_multipart(request: Request, storage: Storage, job_id: str, cap: int, sha) -> Upload:
    """Streams a multipart body: the ``volume`` part to ``input<suffix>`` in the job folder
    (through a temporary name), the ``options`` part (small) into memory."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    boundary = params.get(b"boundary")
    if not boundary:
        raise problems.invalid("multipart body without a boundary", field="content-type")

    state: dict = {"name": None, "filename": None, "hname": b"", "hval": b"", "disp": b"",
                   "writer": None, "buf": None, "options": None, "file": None, "stored": None,
                   "size": 0, "error": None}

    def on_part_begin():
        state.update(name=None, filename=None, disp=b"", writer=None, buf=None)

    def on_header_field(data, start, end):
        state["hname"] += data[start:end]

    def on_header_value(data, start, end):
        state["hval"] += data[start:end]

    def on_header_end():
        if state["hname"].lower() == b"content-disposition":
            state["disp"] = state["hval"]
        state["hname"], state["hval"] = b"", b""

    def on_headers_finished():
        _, opts = parse_options_header(state["disp"])
        name = opts.get(b"name", b"").decode("utf-8", "replace")
        state["name"] = name
        if name == "volume":
            if state["file"] is not None:
                raise problems.invalid("more than one volume part", field="volume")
            fname = opts.get(b"filename", b"").decode("utf-8", "replace")
            if not fname:
                raise problems.invalid("the volume part needs a file name (its extension names "
                                       "the format)", field="volume")
            stored = "input" + _suffix(Path(fname).name)
            state.update(file=Path(fname).name, stored=stored,
                         writer=AtomicWriter(storage.path(job_id, stored)))
        elif name == "options":
            state["buf"] = bytearray()
        else:
            raise problems.invalid(f"unknown form part {name!r}; expected volume and options",
                                   field=name or "multipart")

    def on_part_data(data, start, end):
        if state["writer"] is not None:
            state["writer"].write(data[start:end])
            state["size"] += end - start
        elif state["buf"] is not None:
            state["buf"] += data[start:end]
            if len(state["buf"]) > d.MAX_OPTIONS_BYTES:
                raise problems.too_large("MAX_OPTIONS_BYTES", d.MAX_OPTIONS_BYTES,
                                         f"the options part exceeds {d.MAX_OPTIONS_BYTES} bytes")

    def on_part_end():
        if state["writer"] is not None:
            state["writer"].commit()
            state["writer"] = None
        elif state["buf"] is not None:
            state["options"] = bytes(state["buf"]).decode("utf-8", "replace")
            state["buf"] = None

    parser = MultipartParser(boundary, {
        "on_part_begin": on_part_begin, "on_part_data": on_part_data, "on_part_end": on_part_end,
        "on_header_field": on_header_field, "on_header_value": on_header_value,
        "on_header_end": on_header_end, "on_headers_finished": on_headers_finished})
    try:
        async for chunk in _capped_stream(request, cap, sha):
            parser.write(chunk)
        parser.finalize()
    except problems.Problem:
        raise
    except Exception as e:  # the multipart library's parse errors
        raise problems.invalid(f"malformed multipart body ({type(e).__name__})",
                               field="multipart") from None
    finally:
        if state["writer"] is not None:
            state["writer"].abort()
    if state["file"] is None or not storage.exists(job_id, state["stored"]):
        raise problems.invalid("a volume upload needs a `volume` file part", field="volume")
    return Upload(state["options"], state["file"], state["stored"], state["size"])


# --- validation ---------------------------------------------------------------------------------

def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def loads(text, field: str):
    """Strict JSON: no NaN/Infinity, bounded nesting; errors are 422 naming ``field``."""
    try:
        return json.loads(text, parse_constant=_no_constant)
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
        return MeshOptions.model_validate(raw)
    except ValidationError as e:
        raise problems.validation_problem(e.errors(include_url=False), prefix="options") from None


def parse_csg(spec) -> tuple[list[float], dict]:
    """Validates the spec with mesher.csg; returns the box extent (x, y, z) and the spec."""
    from mesher.csg import parse_spec
    try:
        parsed = parse_spec(spec)
        lo, hi = _box_of(parsed)
    except InputError as e:
        field = "csg" + ("." + e.field if e.field else "")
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


def check_tets(estimate: int, opts: MeshOptions, settings: Settings) -> int:
    cap = settings.max_tets
    if estimate > cap:
        raise problems.too_large(
            "MAX_TETS", cap, f"the options would give about {estimate} tets, over MAX_TETS = {cap}"
            "; raise h_max/h_min/h_surface or mesh a smaller box")
    if opts.max_tets is not None and estimate > opts.max_tets:
        raise problems.too_large(
            "max_tets", opts.max_tets, f"the options would give about {estimate} tets, over the "
            f"job's own max_tets = {opts.max_tets}")
    return min(cap, opts.max_tets or cap)


def check_active(r: redis.Redis, owner: str, settings: Settings) -> None:
    if records.count_active(r, owner) >= settings.max_active_jobs_per_owner:
        raise problems.too_many_jobs(settings.max_active_jobs_per_owner)


# --- idempotency --------------------------------------------------------------------------------

def _idem_key(owner: str, key: str) -> str:
    return f"{records.PREFIX}:idem:{owner}:{hashlib.sha256(key.encode()).hexdigest()}"


def idempotent_lookup(r: redis.Redis, owner: str, key: str, body_sha: str) -> Optional[str]:
    """The job id a previous request with this key created, if its body was the same; 422 when
    the key was used with another body."""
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
    other = idempotent_lookup(r, owner, key, body_sha)
    return other


# --- the submission ------------------------------------------------------------------------------

async def submit(request: Request, owner: str, settings: Settings, r: redis.Redis,
                 storage: Storage) -> tuple[JobRecord, bool]:
    """Reads, validates and queues a submission. Returns (record, created)."""
    idem = request.headers.get("idempotency-key")
    if idem is not None and not (0 < len(idem) <= 255):
        raise problems.invalid("Idempotency-Key must have 1 to 255 characters",
                               field="Idempotency-Key")
    if idem is None:
        check_active(r, owner, settings)
    ctype, _ = parse_options_header(request.headers.get("content-type", ""))
    ctype = ctype.decode().lower() if isinstance(ctype, bytes) else str(ctype).lower()
    job_id = new_job_id()
    sha = hashlib.sha256()
    storage.ensure()
    storage.create_job_dir(job_id)
    try:
        if ctype == "application/json":
            body = b"".join([c async for c in _capped_stream(request, settings.max_upload_bytes, sha)])
            kind, opts, extent, voxel, input_name, input_file, payload = _json_submission(body)
        elif ctype == "multipart/form-data":
            up = await read_multipart(request, storage, job_id, settings.max_upload_bytes, sha)
            opts = parse_options(up.options_text)
            shape = await anyio.to_thread.run_sync(
                peek_volume, storage.path(job_id, up.stored_as), opts, settings, up.file_name)
            extent, voxel = limits.volume_extent(shape, opts)
            if not all(x > 0 for x in extent):
                raise problems.invalid("options.crop: the crop leaves no voxel", field="options.crop")
            kind, input_name, input_file, payload = "volume", up.file_name, up.stored_as, None
        else:
            raise problems.Problem(
                415, "unsupported-media-type", "Unsupported media type",
                "send application/json ({csg, options}) or multipart/form-data (volume, options)",
                field="content-type")
        body_sha = sha.hexdigest()
        if idem is not None:
            existing = idempotent_lookup(r, owner, idem, body_sha)
            if existing is not None:
                rec = records.get(r, existing)
                if rec is not None:
                    storage.delete(job_id)
                    return rec, False
                r.delete(_idem_key(owner, idem))  # its job was removed: the key is free again
        factor = d.SURFACE_FACTOR_CSG if kind == "csg" else d.SURFACE_FACTOR_VOLUME
        estimate = limits.estimate_tets(extent, opts, voxel=voxel, surface_factor=factor)
        max_tets = check_tets(estimate, opts, settings)
        if idem is not None:
            check_active(r, owner, settings)
            ttl = int(min(d.IDEMPOTENCY_HOURS, settings.retention_hours) * 3600)
            other = idempotent_claim(r, owner, idem, body_sha, job_id, ttl)
            if other is not None:
                rec = records.get(r, other)
                if rec is None:
                    raise problems.conflict("a request with this Idempotency-Key is in progress")
                storage.delete(job_id)
                return rec, False
        if payload is not None:
            storage.write_bytes(job_id, input_file, payload)
        stored_opts = opts.model_dump(mode="json", exclude_unset=True)
        stored_opts["max_tets"] = max_tets
        rec = JobRecord(id=job_id, owner=owner, options=stored_opts, input_kind=kind,
                        input_name=input_name, input_file=input_file, estimated_tets=estimate,
                        timeout_s=limits.timeout_for(estimate, settings.job_timeout_s),
                        body_sha256=body_sha)
        records.create(r, rec)
        try:
            rq_queue.enqueue(r, job_id, timeout_s=rec.timeout_s, result_ttl_s=settings.result_ttl_s,
                             failure_ttl_s=settings.failure_ttl_s, name=settings.queue_name)
        except BaseException:
            records.delete(r, job_id, owner)
            raise
        return rec, True
    except BaseException:
        storage.delete(job_id)
        raise


def _json_submission(body: bytes):
    doc = loads(body, "body")
    if not isinstance(doc, dict):
        raise problems.invalid("body: must be a JSON object {csg, options}", field="body")
    unknown = sorted(set(doc) - {"csg", "options"})
    if unknown:
        raise problems.invalid(f"{unknown[0]}: is not a known field (expected csg, options)",
                               field=unknown[0])
    if "csg" not in doc:
        raise problems.invalid("csg: is required (volumes are sent as multipart/form-data)",
                               field="csg")
    opts = parse_options(doc.get("options") or {})
    extent, spec = parse_csg(doc["csg"])
    payload = json.dumps(spec, separators=(",", ":")).encode()
    return "csg", opts, extent, None, "csg.json", "input.json", payload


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

def public(rec: JobRecord, storage: Storage, base: str = "", with_stats: bool = True) -> dict:
    stats = None
    if with_stats and rec.status == records.SUCCEEDED:
        try:
            stats = json.loads(storage.path(rec.id, d.STATS_FILE).read_text())
        except (OSError, ValueError):
            stats = None
    me = f"{base}/v1/jobs/{rec.id}"
    return {
        "id": rec.id, "status": rec.status,
        "progress": {"stage": rec.progress_stage, "fraction": rec.progress_fraction},
        "created_at": rec.created_at, "started_at": rec.started_at,
        "finished_at": rec.finished_at, "options": rec.options,
        "input": {"kind": rec.input_kind, "name": rec.input_name},
        "estimated_tets": rec.estimated_tets, "attempts": rec.attempts,
        "error": rec.error, "stats": stats,
        "links": {"self": me, "mesh": {f: f"{me}/mesh?format={f}" for f in d.MESH_FILES},
                  "stats": f"{me}/stats"},
    }
