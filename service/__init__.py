"""The bccmesh HTTP service (docs/design.md §4): FastAPI app, uploads, job records in Redis, RQ queue.

The service validates inputs with the mesher's pure-Python models (options, CSG grammar, volume
headers) and never imports the C++ core: meshing happens in the workers (``worker/``).
"""
