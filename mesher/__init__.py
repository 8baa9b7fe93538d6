"""bccmesh: tetrahedral meshes of voxel volumes and CSG shapes.

The algorithm is the one of Petrasch et al. (BCC lattice, red-green refinement, boundary
conformity by shifting and splitting, optimization-based smoothing, surface roughness); the
C++ core lives in the private extension ``mesher._core``.
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import Canceled, InputError, LimitError, MesherError  # noqa: E402
from .options import MeshOptions  # noqa: E402

__all__ = ["Canceled", "InputError", "LimitError", "MesherError", "MeshOptions", "__version__"]
