"""Public schemas of the API (what clients send and get back)."""
from __future__ import annotations

from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

from mesher.options import MeshOptions

from .defaults import MESH_FILES

Status = Literal["queued", "running", "succeeded", "failed", "canceled"]

SPHERE_SPEC = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
               "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}


class CsgSubmission(BaseModel):
    """A CSG job: the spec (DESIGN §3, `openapi/csg.schema.json`) and the mesh options."""
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"csg": SPHERE_SPEC, "options": {"h_max": 0.2, "h_min": 0.05}}]})
    csg: dict[str, Any] = Field(description="CSG spec: {box: {min, max}, shape: node}")
    options: MeshOptions = Field(default_factory=MeshOptions)


class VolumeSubmission(BaseModel):
    """A volume job: multipart/form-data with a `volume` file part and an `options` JSON part."""
    volume: bytes = Field(json_schema_extra={"format": "binary"},
                          description="The scan: .npy .npz .raw .tif/.tiff .nrrd .nii/.nii.gz "
                          ".mha .zip (of 2-D TIFF slices); the format follows the file name")
    options: Optional[str] = Field(None, description="MeshOptions as JSON text",
                                   examples=['{"threshold": 128, "phase": "above", '
                                             '"spacing": [1, 1, 1], "h_max": 16}'])


class Progress(BaseModel):
    stage: Optional[str] = Field(None, description="Pipeline stage the core reports")
    fraction: float = Field(0.0, ge=0, le=1, description="Fraction of the stage done")


class InputInfo(BaseModel):
    kind: Literal["csg", "volume"]
    name: Optional[str] = None


class JobLinks(BaseModel):
    self: str
    mesh: dict[str, str] = Field(description=f"format -> download URL ({', '.join(MESH_FILES)})")
    stats: str


class JobPublic(BaseModel):
    id: str
    status: Status
    progress: Progress
    created_at: str
    started_at: Optional[str] = None
    finished_at: Optional[str] = None
    options: dict[str, Any]
    input: InputInfo
    estimated_tets: int
    attempts: int = 0
    error: Optional[dict[str, Any]] = Field(
        None, description="Problem object with error_class: input|crash|timeout|lost|canceled")
    stats: Optional[dict[str, Any]] = Field(None, description="Statistics JSON when succeeded")
    links: JobLinks


class JobList(BaseModel):
    items: list[JobPublic]
    total: int
    limit: int
    offset: int
    next: Optional[str] = Field(None, description="URL of the next page, if any")


class Health(BaseModel):
    status: Literal["ok", "unavailable"]
    checks: dict[str, bool] = Field(default_factory=dict)
