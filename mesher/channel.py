"""Channel set-up (paper §5, Fig. 11): the sample sits in a straight square channel; empty
sections (all fluid) of length ``inlet_length`` and ``outlet_length`` pad it before and after it
along the flow axis. The box faces across the flow axis become the ``inlet`` and ``outlet``
patches, the four others the ``wall``; the object's surface stays ``interface``.

With the rotated lattice the flow axis defaults to y: the rotated lattice matches the x and z
faces of the box but not the y faces (paper §3.1), and the inlet and outlet faces are the ones a
flow solver least needs to be lattice planes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    @classmethod
    def from_options(cls, options: MeshOptions) -> "ChannelSetup | None":
        """The set-up the options ask for, or None (no flow axis and no inlet/outlet lengths)."""
        if options.flow_axis is None and options.inlet_length == 0 and options.outlet_length == 0:
            return None
        axis = options.flow_axis or ("y" if options.orientation == "rotated" else "x")
        return cls(AXES[axis], float(options.inlet_length), float(options.outlet_length))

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
        """The domain over the channel's box; outside the sample the channel is empty (fluid =
        outside the object)."""
        if self.inlet_length == 0 and self.outlet_length == 0:
            return domain
        sample_lo, sample_hi = domain.box
        lo, hi = self.box(sample_lo, sample_hi)
        if getattr(domain, "kind", None) == "csg":
            # A CSG shape may reach beyond the sample box (a halfspace, a complement): clip it to
            # the sample so that the added sections are empty.
            from .domain import CsgDomain

            from .csg import CsgSpec

            sample = {"box": {"min": list(sample_lo), "max": list(sample_hi)}}
            spec = CsgSpec.model_validate({"box": {"min": list(lo), "max": list(hi)},
                                           "shape": {"intersection": [domain.spec.shape, sample]}})
            return CsgDomain(spec, info=dict(domain.info), threads=domain.threads)
        return domain.with_box(lo, hi)  # voxels: padded with the not-solid fill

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
        mesh.info["channel"] = {"flow_axis": self.axis_name, "inlet_length": self.inlet_length,
                                "outlet_length": self.outlet_length}
