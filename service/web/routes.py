"""API routes the web page uses besides the jobs API. They reuse the submission's own rules
(``service.jobs``, ``service.limits``), so the page shows the numbers a submission would get."""
from __future__ import annotations

import math
from typing import Any, Optional

from fastapi import APIRouter, Request
from pydantic import BaseModel, ConfigDict, Field

from jobs import defaults as d
from .. import jobs, limits, problems
from ..deps import CurrentOwner, RedisDep, SettingsDep, StorageDep
from ..routes.jobs import _err, _file_response, _succeeded_file

router = APIRouter(prefix="/v1", tags=["web"])


class Limits(BaseModel):
    max_upload_bytes: int
    max_voxels: int
    max_tets: int
    max_active_jobs_per_owner: int
    job_timeout_s: int
    retention_hours: float


class Me(BaseModel):
    owner: str = Field(description="The caller's owner name (`local` in open mode)")
    open: bool = Field(description="True when the service runs without API keys")
    limits: Limits
    volume_formats: list[str] = Field(description="File name endings of volume uploads")
    mesh_formats: list[str] = Field(description="Formats of GET /v1/jobs/{id}/mesh")
    default_mesh_formats: list[str] = Field(description="The formats a job writes when its "
                                            "submission names none")
    poll_s: int = Field(description="Seconds between two polls of an unfinished job")


class EstimateRequest(BaseModel):
    """A volume's shape (Z, Y, X) from its header, or a CSG spec; and the options."""
    model_config = ConfigDict(extra="forbid")
    shape: Optional[tuple[int, int, int]] = None
    csg: Optional[dict[str, Any]] = None
    options: dict[str, Any] = Field(default_factory=dict)


class Estimate(BaseModel):
    estimated_tets: int
    max_tets: int = Field(description="The cap the job would run with")
    voxels: Optional[int] = None


@router.get("/me", operation_id="get_me", response_model=Me,
            summary="The caller, the service's limits and formats (for clients before a submit)",
            responses=_err(401, 503))
def get_me(request: Request, owner: CurrentOwner, settings: SettingsDep):
    return {"owner": owner, "open": request.app.state.keyring.open,
            "limits": {k: getattr(settings, k) for k in Limits.model_fields},
            "volume_formats": list(jobs.VOLUME_SUFFIXES), "mesh_formats": list(d.MESH_FILES),
            "default_mesh_formats": list(d.DEFAULT_MESH_FORMATS),
            "poll_s": d.RETRY_AFTER_POLL_S}


@router.post("/estimate", operation_id="estimate_job", response_model=Estimate,
             summary="The size estimate and limit checks a submission with this shape or CSG "
                     "spec and these options would get (nothing is queued)",
             responses=_err(400, 401, 413, 422))
def estimate_job(body: EstimateRequest, owner: CurrentOwner, settings: SettingsDep):
    opts = jobs.parse_options(body.options)
    voxels = None
    if (body.shape is None) == (body.csg is None):
        raise problems.invalid("give either shape (of a volume) or csg", field="shape")
    if body.csg is not None:
        extent, _ = jobs.parse_csg(body.csg)
        kind, voxel = "csg", None
    else:
        if min(body.shape) < 1:
            raise problems.invalid("shape: every axis needs at least one voxel", field="shape")
        voxels = math.prod(body.shape)
        if voxels > settings.max_voxels:
            raise problems.too_large("MAX_VOXELS", settings.max_voxels,
                                     f"the volume has {voxels} voxels {tuple(body.shape)}, over "
                                     f"MAX_VOXELS = {settings.max_voxels}")
        extent, voxel = limits.volume_extent(body.shape, opts)
        if not all(x > 0 for x in extent):
            raise problems.invalid("options.crop: the crop leaves no voxel", field="options.crop")
        kind = "volume"
    estimate = jobs._estimate(kind, extent, opts, voxel)
    cap = jobs.check_tets(estimate, opts, settings.max_tets)
    return {"estimated_tets": estimate, "max_tets": cap, "voxels": voxels}


@router.get("/jobs/{job_id}/preview", operation_id="get_preview", tags=["jobs"],
            summary="The bounded 3-D preview extract of a succeeded job (mesher.preview format)",
            responses={200: {"content": {"application/octet-stream": {}}},
                       **_err(401, 404, 409, 503)})
def get_preview(request: Request, job_id: str, owner: CurrentOwner, r: RedisDep,
                storage: StorageDep):
    path = _succeeded_file(r, storage, job_id, owner, d.PREVIEW_FILE)
    return _file_response(request, path, "application/octet-stream")
