"""bccmesh: tetrahedral meshes of voxel volumes and CSG shapes.

The algorithm is the one of Petrasch et al. (BCC lattice, red-green refinement, boundary
conformity by shifting and splitting, optimization-based smoothing, surface roughness); the
C++ core lives in the private extension ``mesher._core``.
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import Canceled, InputError, LimitError, MesherError  # noqa: E402
from .options import MeshOptions  # noqa: E402

__all__ = ["Canceled", "InputError", "LimitError", "MesherError", "MeshOptions", "__version__",
           "Mesh", "generate", "write_mesh", "compute_stats"]

# The mesh API is imported on first use, so that ``import mesher`` (the options model, the
# errors) stays free of the C++ core for the service.
_LAZY = {"Mesh": ".api", "generate": ".api", "write_mesh": ".io.writers", "compute_stats": ".stats"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
