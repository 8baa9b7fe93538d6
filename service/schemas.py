"""Public schemas of the API (what clients send and get back)."""
from __future__ import annotations

from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

from mesher.options import MeshOptions

from jobs.defaults import DEFAULT_MESH_FORMATS, MESH_FILES

#: the download formats, from their one list
MeshFormat = Literal[tuple(MESH_FILES)]  # type: ignore[valid-type]
FORMATS_DESCRIPTION = (
    "Mesh formats the job writes and offers for download, of "
    f"{', '.join(MESH_FILES)}; default {', '.join(DEFAULT_MESH_FORMATS)}. A format brings the "
    "other files of its writer (vtu and vtu_patches). Writing a format costs time: ask only "
    "for what you download")

Status = Literal["queued", "running", "succeeded", "failed", "canceled"]

SPHERE_SPEC = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
               "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}


class CsgSubmission(BaseModel):
    """A CSG job: the spec (docs/design.md §3, `openapi/csg.schema.json`), the mesh options and the mesh
    formats to write."""
    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"csg": SPHERE_SPEC, "options": {"h_max": 0.2, "h_min": 0.05}}]})
    csg: dict[str, Any] = Field(description="CSG spec: {box: {min, max}, shape: node}")
    options: MeshOptions = Field(default_factory=MeshOptions)
    formats: Optional[list[MeshFormat]] = Field(
        None, min_length=1, description=FORMATS_DESCRIPTION)


class VolumeSubmission(BaseModel):
    """A volume job: multipart/form-data with a `volume` file part, an `options` JSON part and an
    optional `formats` JSON part (a list)."""
    volume: bytes = Field(json_schema_extra={"format": "binary"},
                          description="The scan: .npy .npz .raw .tif/.tiff .nrrd .nii/.nii.gz "
                          ".mha .zip (of 2-D TIFF slices); the format follows the file name")
    options: Optional[str] = Field(None, description="MeshOptions as JSON text",
                                   examples=['{"threshold": 128, "phase": "above", '
                                             '"spacing": [1, 1, 1], "h_max": 16}'])
    formats: Optional[str] = Field(None, description="A JSON list of formats. "
                                   + FORMATS_DESCRIPTION, examples=['["msh", "foam"]'])


class Progress(BaseModel):
    stage: Optional[str] = Field(None, description="Pipeline stage the core reports")
    fraction: float = Field(0.0, ge=0, le=1, description="Fraction of the stage done")


class InputInfo(BaseModel):
    kind: Literal["csg", "volume"]
    name: Optional[str] = None


class JobLinks(BaseModel):
    self: str
    mesh: dict[str, str] = Field(description="format -> download URL, for the job's formats")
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
    formats: list[MeshFormat] = Field(description="The mesh formats the job writes (what it "
                                      "asked for, with the other files of their writers)")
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
