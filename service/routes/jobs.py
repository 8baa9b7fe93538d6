"""API v1 jobs (docs/design.md §4). Routes only orchestrate; the rules live in ``service.jobs``."""
from __future__ import annotations

import os
from typing import Annotated

import anyio
from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response

from mesher.io.writers import writers
from jobs import records

from jobs import defaults as d
from .. import jobs, problems
from ..deps import (BearerCredentials, CurrentOwner, RedisDep, SettingsDep, StorageDep,
                    current_owner)
from ..schemas import (SPHERE_SPEC, CsgSubmission, JobList, JobPublic, MeshFormat,
                       VolumeSubmission)
from . import polling

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

PROBLEM = {"content": {problems.MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemModel"}}}}


def _err(*codes: int) -> dict:
    text = {400: "Bad request", 401: "No or wrong API key", 404: "No such job (or not yours)",
            409: "The job has not succeeded (yet)", 413: "A limit (bytes, voxels, tets) is exceeded",
            415: "Neither JSON nor multipart", 416: "Range not satisfiable",
            408: "The request body paused too long", 422: "Invalid input, naming the field",
            429: "Too many active jobs (Retry-After)", 503: "Redis unreachable (Retry-After)",
            507: "The job storage is full or read-only (Retry-After)"}
    return {c: {"description": text[c], **PROBLEM} for c in codes}


#: what a client does with a new job's id (OpenAPI links; the fuzzer follows them too)
_JOB_LINKS = {name: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
              for name, op in (("GetJob", "get_job"), ("DownloadMesh", "download_mesh"),
                               ("GetStats", "get_stats"), ("DeleteJob", "delete_job"))}


SUBMIT_BODY = {
    "required": True,
    "content": {
        "application/json": {
            "schema": {"$ref": "#/components/schemas/CsgSubmission"},
            "examples": {"sphere": {"summary": "A CSG sphere in the unit box",
                                    "value": {"csg": SPHERE_SPEC,
                                              "options": {"h_max": 0.2, "h_min": 0.05},
                                              "formats": ["msh", "vtu"]}}}},
        "multipart/form-data": {
            "schema": {"$ref": "#/components/schemas/VolumeSubmission"},
            "encoding": {"volume": {"contentType": "application/octet-stream"},
                         "options": {"contentType": "application/json"},
                         "formats": {"contentType": "application/json"}},
            "examples": {"ct_scan": {"summary": "A grey-value CT scan, pores below 128",
                                     "value": {"volume": "(binary berea_128.tif)",
                                               "options": '{"threshold": 128, "phase": "below", '
                                                          '"spacing": [1, 1, 1], "h_max": 16}',
                                               "formats": '["msh", "foam"]'}}}},
    },
}


def _owned(r, job_id: str, owner: str):
    rec = records.get(r, job_id) if len(job_id) == 32 else None
    if rec is None or rec.owner != owner:
        raise problems.not_found()
    return rec


def _job_response(rec, storage, status_code: int = 200, headers: dict | None = None):
    h = dict(headers or {})
    if rec.active:
        h["Retry-After"] = str(d.RETRY_AFTER_POLL_S)
    return JSONResponse(jobs.public(rec, storage), status_code=status_code, headers=h)


@router.post("", operation_id="submit_job", status_code=202, response_model=JobPublic,
             summary="Submit a job: a CSG spec (JSON) or a volume upload (multipart)",
             openapi_extra={"requestBody": SUBMIT_BODY,
                            "parameters": [{"name": "Idempotency-Key", "in": "header",
                                            "required": False, "schema": {"type": "string",
                                                                          "maxLength": 255},
                                            "description": "Same key and content (the JSON body, "
                                            "or the upload's parts): the same job; same key, "
                                            "other content: 422"}]},
             responses={202: {"description": "Queued; Location names the job",
                              "headers": {"Location": {"schema": {"type": "string"}}},
                              "links": _JOB_LINKS},
                        **_err(400, 401, 408, 413, 415, 422, 429, 503, 507)})
async def submit_job(request: Request, owner: CurrentOwner, settings: SettingsDep, r: RedisDep,
                     storage: StorageDep):
    rec, _created = await jobs.submit(request, owner, settings, r, storage)
    return _job_response(rec, storage, 202, {"Location": f"/v1/jobs/{rec.id}"})


# The two reads clients poll are answered by routes/polling.py, before FastAPI's routing (it is
# installed as a pure ASGI layer by create_app); these routes document them and serve what
# that layer passes on, with the same functions. Only the bearer credentials are a dependency
# (they make the OpenAPI security scheme).

@router.get("", operation_id="list_jobs", response_model=JobList,
            summary="The caller's jobs, newest first (items without stats: follow links.stats)",
            responses=_err(401, 422, 503))
async def list_jobs(request: Request, cred: BearerCredentials,
                    limit: Annotated[int, Query(ge=1, le=d.PAGE_LIMIT_MAX)] = d.PAGE_LIMIT,
                    offset: Annotated[int, Query(ge=0, le=2**31 - 1)] = 0):
    owner = await current_owner(request, cred)
    return Response(await polling.job_page(request.app.state, owner, limit, offset),
                    media_type="application/json")


@router.get("/{job_id}", operation_id="get_job", response_model=JobPublic,
            summary="A job: status, progress, error, stats",
            responses={200: {"headers": {"Retry-After": {"schema": {"type": "integer"},
                                         "description": "while queued or running"}}},
                       **_err(401, 404, 503)})
async def get_job(request: Request, job_id: str, cred: BearerCredentials):
    owner = await current_owner(request, cred)
    body, active = await polling.job_status(request.app.state, owner, job_id)
    return Response(body, media_type="application/json",
                    headers={"Retry-After": str(d.RETRY_AFTER_POLL_S)} if active else None)


def _succeeded_file(r, storage, job_id: str, owner: str, name: str, rec=None):
    rec = rec or _owned(r, job_id, owner)
    if rec.status != records.SUCCEEDED:
        raise problems.conflict(f"the job is {rec.status}, not succeeded", job_status=rec.status)
    path = storage.path(job_id, name)
    if not path.is_file():
        raise problems.not_found("file (the job's files were deleted)")
    return path


def _file_response(request: Request, path, media_type: str, filename: str | None = None):
    resp = FileResponse(path, media_type=media_type, filename=filename, stat_result=os.stat(path))
    etag = resp.headers.get("etag")
    inm = request.headers.get("if-none-match")
    if etag and inm and (inm.strip() == "*" or etag in [t.strip() for t in inm.split(",")]):
        return Response(status_code=304, headers={"ETag": etag})
    resp.headers["Cache-Control"] = "private, max-age=3600"
    return resp


#: the formats of the writers' registry, each with what it is and who reads it
FORMATS_TEXT = "; ".join(f"{f} = {w.description} ({w.solver})" + (", a zip" if w.bundled else "")
                         for f, w in writers().items()) + "; vtu_patches = the vtu's boundary triangles"


@router.get("/{job_id}/mesh", operation_id="download_mesh",
            summary="The mesh file in one of the formats of the writers' registry",
            description=FORMATS_TEXT,
            response_class=FileResponse,
            responses={200: {"content": {"application/octet-stream": {}},
                             "description": "The mesh; Range and ETag supported"},
                       206: {"description": "Partial content (Range)"},
                       304: {"description": "Not modified (If-None-Match)"},
                       **_err(401, 409, 416, 422, 503),
                       404: {"description": "No such job (or not yours), or a format the job did "
                                            "not ask for at submit", **PROBLEM}})
def download_mesh(request: Request, job_id: str, owner: CurrentOwner, r: RedisDep,
                  storage: StorageDep,
                  format: Annotated[MeshFormat, Query()] = "msh"):
    name, _fmt = d.MESH_FILES[format]
    rec = _owned(r, job_id, owner)
    if format not in d.job_formats(rec.formats):  # never written: waiting would not help
        raise problems.Problem(
            404, "format-not-requested", "Format not requested",
            f"the job did not ask for format {format}; its formats are "
            f"{', '.join(d.job_formats(rec.formats))}. Name the formats a job writes at submit: "
            f'"formats": ["{format}"] in the JSON body, or a `formats` part (a JSON list) in '
            "a volume upload", field="format")
    path = _succeeded_file(r, storage, job_id, owner, name, rec)
    # <id>.msh, <id>-msh22.msh, <id>.vtu, <id>_patches.vtu, <id>-foam.zip ...: the stored
    # name with the job's id for "mesh"
    media = "application/zip" if name.endswith(".zip") else "application/octet-stream"
    return _file_response(request, path, media, job_id + name.removeprefix("mesh"))


@router.get("/{job_id}/stats", operation_id="get_stats",
            summary="The quality statistics JSON (docs/design.md §4)",
            responses={200: {"content": {"application/json": {}}}, **_err(401, 404, 409, 503)})
def get_stats(request: Request, job_id: str, owner: CurrentOwner, r: RedisDep, storage: StorageDep):
    path = _succeeded_file(r, storage, job_id, owner, d.STATS_FILE)
    return _file_response(request, path, "application/json")


@router.delete("/{job_id}", operation_id="delete_job",
               summary="Cancel a queued or running job and delete its files; remove a finished one",
               response_model=JobPublic,
               responses={200: {"description": "The job, now canceled"},
                          204: {"description": "A finished job: removed with its files"},
                          **_err(401, 404, 503)})
async def delete_job(job_id: str, owner: CurrentOwner, r: RedisDep, storage: StorageDep):
    rec = await anyio.to_thread.run_sync(_owned, r, job_id, owner)
    after = await anyio.to_thread.run_sync(jobs.cancel_or_delete, r, storage, rec)
    if after is None:
        return Response(status_code=204)
    return _job_response(after, storage)
