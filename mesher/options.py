"""The one options model of bccmesh (docs/design.md §5: the same names on the CLI, in the Python API and
in the HTTP ``options`` object). Lengths are in the physical units of the input (voxel spacing
for volumes, the CSG spec's own units). ``None`` means "derive a default from the input".

The options of the C++ core are declared once, in ``mesher.option_table`` (name, type, default,
bounds, help), which also generates the core's side at build time; this module builds their
fields from it and declares the options that only Python reads (the inside rule, the readers,
the channel, the writers). ``validate_options`` is the one validation every entry point calls.

The model is pure Python (pydantic) so that the service can validate options without the core.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, Optional, Union

from pydantic import (ConfigDict, Field, ValidationError, ValidationInfo, create_model,
                      field_validator, model_validator)

from .errors import InputError
from .option_table import CORE_OPTIONS, CoreOption, core_names

#: A region name every output format carries unchanged (Gmsh physical names, Abaqus ELSETs,
#: OpenFOAM and Fluent zones, XDMF attributes): no spaces, quotes or commas.
REGION_NAME_PATTERN = r"^[A-Za-z][A-Za-z0-9_-]{0,63}$"
RegionName = Annotated[str, Field(pattern=REGION_NAME_PATTERN)]


def _core_field(o: CoreOption) -> tuple[Any, Any]:
    """The pydantic field of one row of the core's option table."""
    if o.kind == "choice":
        tp: Any = Literal[o.choices]
        if o.labels:  # (a labelled volume's materials, docs/labels.md)
            tp = Union[Literal[o.choices + ("all",)], list[int]]
    else:
        tp = float if o.kind == "real" else int
    if o.default is None:
        tp = Optional[tp]
    bounds = {k: getattr(o, k) for k in ("gt", "ge", "lt", "le") if getattr(o, k) is not None}
    return tp, Field(o.default, description=o.help, **bounds)


#: The fields of the core's options (mesher/option_table.py), the base of MeshOptions.
CoreOptions = create_model("CoreOptions", __config__=ConfigDict(extra="forbid"),
                           **{o.name: _core_field(o) for o in CORE_OPTIONS})


class MeshOptions(CoreOptions):
    """Every option of a meshing run. Unknown names are refused (so a typo is a clear error)."""

    model_config = ConfigDict(extra="forbid", frozen=False)

    # --- regions (the core's fields, sizing, lattice, conformity, smoothing and the max_tets
    # limit, are CoreOptions' from mesher/option_table.py) ------------------------------------
    region_names: Optional[Union[tuple[RegionName, RegionName], dict[int, RegionName]]] = Field(
        None, description="Names of the two regions in every output file and in the "
        "statistics: the object (where the inside rule holds), then its complement. "
        "Default: inside, outside. 1 to 64 letters, digits, _ or -, starting with a letter. "
        "A labelled volume: label=name pairs (0=pore,1=quartz); default label_<value>.")
    # --- volume inputs (docs/design.md §3) ----------------------------------------------------------
    threshold: Optional[Union[float, Literal["otsu"]]] = Field(
        None, description="Grey-value threshold, or 'otsu'. Needs phase.")
    phase: Optional[Literal["above", "below"]] = Field(
        None, description="Inside where value >= threshold (above) or <= threshold (below).")
    interval: Optional[tuple[float, float]] = Field(
        None, description="Interval volume: inside where lo <= value <= hi.")
    labels: Optional[list[int]] = Field(
        None, min_length=1, description="Segmented image: inside where the voxel's label is one "
        "of these (nearest voxel, not interpolated).")
    level_set: bool = Field(False, description="Level set / signed distance: inside where value <= 0.")
    phases: Optional[Union[list[float], str]] = Field(
        None, description="Grey data in phases for material all or a list of labels: thresholds "
        "t1,t2,... (label 0 below t1, label i from t_i on), or multiotsu:K (K classes by "
        "scikit-image's threshold_multiotsu, labels 0..K-1 from dark to bright).")
    spacing: Optional[tuple[float, float, float]] = Field(
        None, description="Voxel size (sx, sy, sz); default from the file header, else 1.")
    origin: Optional[tuple[float, float, float]] = Field(
        None, description="Physical position of the first voxel's corner; default header or 0.")
    array: Optional[str] = Field(None, description="Name of the array inside an .npz file.")
    shape: Optional[tuple[int, int, int]] = Field(None, description="Raw files: shape (Z, Y, X).")
    dtype: Optional[str] = Field(None, description="Raw files: numpy dtype name, e.g. uint8.")
    byte_order: Literal["little", "big"] = Field("little", description="Raw files: byte order.")
    crop: Optional[tuple[int, int, int, int, int, int]] = Field(
        None, description="Voxel index crop Z0 Z1 Y0 Y1 X0 X1 (half-open).")
    keep_largest: bool = Field(False, description="Keep only the largest connected inside component.")
    min_piece_volume: Optional[float] = Field(
        None, ge=0, description="Face-connected pieces of a region smaller than this volume are "
        "removed from the mesh (material both: they join the other region, so that the box stays "
        "filled); a region's largest piece (most tets) is always kept; 0 keeps every piece. The statistics "
        "count them (regions.NAME.pieces.dropped). Default: h_min cubed.")
    min_component_voxels: Optional[int] = Field(
        None, ge=1, description="Drop inside components smaller than this many voxels.")
    gaussian_sigma: Optional[float] = Field(
        None, gt=0, description="Gaussian pre-filter of grey data, sigma in voxels.")
    space: Literal["scanner", "voxel"] = Field(
        "scanner", description="NIfTI, NRRD, MetaImage: place the mesh in the file's world "
        "space (the header's rotations and flips applied to the nodes), or keep the array's "
        "axes (voxel: spacing and origin only).")

    # --- outputs (channel set-up, paper Fig. 11) --------------------------------------------
    flow_axis: Optional[Literal["x", "y", "z"]] = Field(
        None, description="Pad the sample with fluid-filled channel sections along this axis. "
        "Default with inlet/outlet lengths: y for rotated orientation, else x.")
    inlet_length: float = Field(0.0, ge=0, description="Length of the inlet section (fluid).")
    outlet_length: float = Field(0.0, ge=0, description="Length of the outlet section (fluid).")
    fluid: Optional[Literal["inside", "outside"]] = Field(
        None, description="Which phase is the fluid that fills the inlet and outlet sections: "
        "inside (where the inside rule holds, e.g. the pore space of a scan) or outside. "
        "Default: the meshed phase (material inside or outside); outside with material both.")

    # --- output files (read by the writers, mesher/io/writers) -----------------------------
    ascii: bool = Field(
        False, description="Write the Gmsh formats (msh, msh22) and the OpenFOAM polyMesh (foam) "
        "as ASCII text instead of binary: gmshToFoam and dolfin-convert read ASCII Gmsh only.")
    patch_types: Optional[dict[str, Literal["patch", "wall", "symmetry"]]] = Field(
        None, description="Boundary type per patch name in the foam and fluent files, e.g. "
        "xmin=symmetry,ymax=wall. Default: inlet, outlet and box faces patch; wall and "
        "interface wall.")

    @field_validator("fluid")
    @classmethod
    def _fluid_is_meshed(cls, fluid, info: ValidationInfo):
        # Sections of a phase that is not meshed leave the inlet and outlet without faces.
        d = info.data
        material = d.get("material")
        sections = (d.get("inlet_length") or 0) > 0 or (d.get("outlet_length") or 0) > 0
        if fluid is not None and material in ("inside", "outside") and fluid != material and sections:
            raise ValueError(f"the inlet and outlet sections would be {fluid} while material "
                             f"{material} meshes the {material} phase only, so they would have "
                             f"no faces: set fluid {material}, or material {fluid} or both")
        return fluid

    @field_validator("material", mode="before")
    @classmethod
    def _material_text(cls, v):
        """The command line's form of a list of labels, ``1,2,5``, as a list."""
        if isinstance(v, str) and v not in ("inside", "outside", "both", "all"):
            try:
                return [int(x) for x in v.replace(" ", "").split(",") if x]
            except ValueError:
                raise ValueError(f"expected inside, outside, both, all or labels A,B,..., got {v!r}") from None
        return v

    @field_validator("phases", mode="before")
    @classmethod
    def _phases_text(cls, v):
        """``multiotsu:K`` (2 <= K <= 32), or the thresholds as a list or ``t1,t2,...``."""
        if isinstance(v, str) and not v.startswith("multiotsu:"):
            try:
                v = [float(x) for x in v.replace(" ", "").split(",") if x]
            except ValueError:
                raise ValueError(f"expected thresholds t1,t2,... or multiotsu:K, got {v!r}") from None
        if isinstance(v, str):
            k = v.removeprefix("multiotsu:")
            if not k.isdigit() or not 2 <= int(k) <= 32:
                raise ValueError(f"multiotsu:K needs 2 <= K <= 32, got {v!r}")
        elif isinstance(v, list) and (not v or any(b <= a for a, b in zip(v, v[1:]))):
            raise ValueError("phases: give increasing thresholds t1 < t2 < ...")
        return v

    @field_validator("region_names", mode="before")
    @classmethod
    def _region_names_text(cls, v):
        """The command line's forms: two names, or label=name pairs ``0=pore,1=quartz``."""
        if isinstance(v, (list, tuple)) and len(v) == 1:
            v = v[0]
        if isinstance(v, str):
            out = {}
            for item in filter(None, (x.strip() for x in v.split(","))):
                label, sep, name = item.partition("=")
                try:
                    out[int(label)] = name.strip()
                except ValueError:
                    raise ValueError(f"expected label=name, got {item!r}") from None
                if not sep:
                    raise ValueError(f"expected label=name, got {item!r}")
            return out
        return v

    @property
    def labelled(self) -> bool:
        """Does the material option ask for the labels of a labelled volume (docs/labels.md)?"""
        return self.material == "all" or isinstance(self.material, list)

    @field_validator("patch_types", mode="before")
    @classmethod
    def _patch_types_text(cls, v):
        """The command line's form, ``name=type,name=type``, as a mapping."""
        if isinstance(v, str):
            out = {}
            for item in filter(None, (x.strip() for x in v.split(","))):
                name, sep, kind = item.partition("=")
                if not sep or not name.strip():
                    raise ValueError(f"expected name=type, got {item!r}")
                out[name.strip()] = kind.strip()
            return out
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "MeshOptions":
        if self.h_max is not None and self.h_min is not None and self.h_min > self.h_max:
            raise ValueError(f"h_min ({self.h_min}) must not exceed h_max ({self.h_max})")
        rules = [self.threshold is not None, self.interval is not None,
                 self.labels is not None, self.level_set]
        if sum(rules) > 1:
            raise ValueError("give at most one inside rule: threshold, interval, labels or level_set")
        if self.threshold is not None and self.phase is None:
            raise ValueError("threshold needs phase (above or below)")
        if self.interval is not None and self.interval[0] > self.interval[1]:
            raise ValueError("interval: lo must not exceed hi")
        if self.spacing is not None and min(self.spacing) <= 0:
            raise ValueError("spacing must be positive")
        if isinstance(self.region_names, dict):
            if not self.labelled:
                raise ValueError("region names by label (label=name) need material all or a list of labels")
            if len(set(self.region_names.values())) != len(self.region_names):
                raise ValueError("the region names must differ")
        elif self.region_names is not None and self.region_names[0] == self.region_names[1]:
            raise ValueError("the two region names must differ")
        if self.phases is not None and not self.labelled:
            raise ValueError("phases make a labelled volume: they need material all or a list of labels")
        if self.labelled:
            if isinstance(self.material, list) and not self.material:
                raise ValueError("material: give at least one label")
            if sum(rules):
                raise ValueError("material all or a list of labels meshes the labels of the volume: "
                                 "it takes no inside rule (threshold, interval, labels or level_set)")
            if self.inlet_length > 0 or self.outlet_length > 0:
                raise ValueError("inlet and outlet sections are not available with labelled materials")
            if self.keep_largest or self.min_component_voxels is not None:
                raise ValueError("keep_largest and min_component_voxels are not available with labelled materials")
        return self

    def core_dict(self) -> dict:
        """The subset the C++ core takes (the rows of mesher/option_table.py), with the sizes
        resolved by the caller beforehand (``mesher.api.resolve_options``)."""
        d = {k: getattr(self, k) for k in core_names()}
        if self.labelled:  # the core's labelled pipeline takes the labels to keep separately
            del d["material"]
        return d


def validate_options(raw: "MeshOptions | dict | None") -> MeshOptions:
    """The one validation of options, for every entry point (API, readers, CLI, service).
    Raises OptionsError naming the first wrong field; its ``errors`` keep pydantic's list."""
    if raw is None:
        return MeshOptions()
    if isinstance(raw, MeshOptions):
        return raw
    try:
        return MeshOptions.model_validate(raw)
    except ValidationError as exc:
        raise OptionsError(exc.errors(include_url=False)) from None


class OptionsError(InputError):
    """Options the model refuses. ``field`` is the first error's dotted location (None for a
    rule between fields), ``errors`` pydantic's list of every error."""

    def __init__(self, errors: list[dict]):
        self.errors = errors
        first = errors[0] if errors else {}
        loc = ".".join(str(x) for x in first.get("loc", ())) or None
        super().__init__(str(first.get("msg", "invalid")).removeprefix("Value error, "),
                         field=loc, source="options")
