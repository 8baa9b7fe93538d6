"""Channel set-up (paper §5, Fig. 11): the sample sits in a straight square channel; sections
of length ``inlet_length`` and ``outlet_length``, all fluid, pad it before and after it along the
flow axis. The box faces across the flow axis become the ``inlet`` and ``outlet`` patches, the
four others the ``wall``; the object's surface stays ``interface``.

The fluid is one of the input's two phases (option ``fluid``): ``inside`` where the inside rule
holds (the pore space of a scan thresholded ``below``), or ``outside`` (the space around a CSG
packing). By default it is the meshed phase, so that the sections are meshed and the inlet and
outlet have faces; with ``material both`` it is ``outside``. A set-up whose sections would be
filled with a phase that is not meshed is refused: its inlet and outlet would have no faces.

With the rotated lattice the flow axis defaults to y: the rotated lattice matches the x and z
faces of the box but not the y faces (paper §3.1), and the inlet and outlet faces are the ones a
flow solver least needs to be lattice planes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .options import MeshOptions

AXES = {"x": 0, "y": 1, "z": 2}
#: channel patch ids after renaming (interface keeps 0)
INTERFACE, INLET, OUTLET, WALL = 0, 1, 2, 3
CHANNEL_PATCH_NAMES = {INTERFACE: "interface", INLET: "inlet", OUTLET: "outlet", WALL: "wall"}


@dataclass(frozen=True)
class ChannelSetup:
    axis: int
    inlet_length: float
    outlet_length: float
    fluid: str = "outside"  # the phase that fills the sections: "inside" or "outside"

    @classmethod
    def from_options(cls, options: MeshOptions) -> "ChannelSetup | None":
        """The set-up the options ask for, or None (no flow axis and no inlet/outlet lengths)."""
        if options.flow_axis is None and options.inlet_length == 0 and options.outlet_length == 0:
            return None
        axis = options.flow_axis or ("y" if options.orientation == "rotated" else "x")
        # MeshOptions refuses a fluid that is not meshed
        fluid = options.fluid or (options.material if options.material != "both" else "outside")
        return cls(AXES[axis], float(options.inlet_length), float(options.outlet_length), fluid)

    @property
    def axis_name(self) -> str:
        return "xyz"[self.axis]

    def box(self, lo, hi) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The channel's box: the sample box lengthened along the flow axis."""
        lo, hi = list(map(float, lo)), list(map(float, hi))
        lo[self.axis] -= self.inlet_length
        hi[self.axis] += self.outlet_length
        return tuple(lo), tuple(hi)

    def apply(self, domain):
        """The domain over the channel's box; outside the sample the channel is all fluid
        (the ``fluid`` phase)."""
        if self.inlet_length == 0 and self.outlet_length == 0:
            return domain
        sample_lo, sample_hi = domain.box
        lo, hi = self.box(sample_lo, sample_hi)
        if getattr(domain, "kind", None) == "csg":
            from .csg import CsgSpec
            from .domain import CsgDomain

            # A CSG shape may reach beyond the sample (a halfspace, a complement): clip it to the
            # sample's slab across the flow axis. The slab reaches past the channel's walls, so
            # that the clip adds no surface on them; and the inside sections are the complement
            # of the clipped complement, so that the object meets them without a zero surface
            # where both touch.
            reach = 2.0 * max(h - l for l, h in zip(lo, hi))
            slab_lo = [l - reach for l in lo]
            slab_hi = [h + reach for h in hi]
            slab_lo[self.axis], slab_hi[self.axis] = sample_lo[self.axis], sample_hi[self.axis]
            slab = {"box": {"min": slab_lo, "max": slab_hi}}
            shape = domain.spec.shape
            if self.fluid == "inside":
                shape = {"complement": {"intersection": [{"complement": shape}, slab]}}
            else:
                shape = {"intersection": [shape, slab]}
            spec = CsgSpec.model_validate({"box": {"min": list(lo), "max": list(hi)},
                                           "shape": shape})
            return CsgDomain(spec, info=dict(domain.info), threads=domain.threads)
        return domain.with_box(lo, hi, fill=domain.fill_value(self.fluid))  # whole voxels

    def describe(self, padded=None) -> dict:
        """The set-up as the statistics report it (``preprocessing.channel``), with the voxels
        a volume was padded by."""
        d = {"flow_axis": self.axis_name, "inlet_length": self.inlet_length,
             "outlet_length": self.outlet_length, "fluid": self.fluid}
        pad = (getattr(padded, "info", None) or {}).get("padding_voxels")
        if pad:
            d["padding_voxels"] = pad
        return d

    def check_faces(self, mesh) -> None:
        """Refuses a mesh whose inlet or outlet has no face (the meshed phase does not reach
        that end of the channel)."""
        for pid, name, length in ((INLET, "inlet", self.inlet_length),
                                  (OUTLET, "outlet", self.outlet_length)):
            if not np.any(mesh.face_patch == pid):
                hint = (f"give {name}_length > 0 (a section of the fluid)" if length == 0 else
                        "mesh the fluid phase")
                raise InputError(f"the {name} has no faces: the meshed phase does not reach the "
                                 f"{'low' if pid == INLET else 'high'} end of the channel along "
                                 f"{self.axis_name}; {hint}", field=f"{name}_length",
                                 source="options")

    def patch_map(self) -> np.ndarray:
        """Core patch id (0 interface, 1..6 xmin..zmax) -> channel patch id."""
        m = np.full(7, WALL, dtype=np.int8)
        m[0] = INTERFACE
        m[1 + 2 * self.axis] = INLET
        m[2 + 2 * self.axis] = OUTLET
        return m

    def rename_patches(self, mesh) -> None:
        """Renames the box-face patches of a mesh of the channel's box in place."""
        mesh.face_patch = self.patch_map()[mesh.face_patch]
        mesh.patch_names = dict(CHANNEL_PATCH_NAMES)
