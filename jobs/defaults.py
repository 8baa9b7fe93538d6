"""Every default of the service and the workers, as a named constant (the RQ habit).

Settings (``jobs.settings``) start from these; limits are safe for a shared departmental
server on a small machine and can be raised per deployment through ``BCCMESH_*`` variables.
"""
from __future__ import annotations

# --- Redis / queue -----------------------------------------------------------------------------
#: Name of the one RQ queue the service enqueues to and the workers listen on.
QUEUE_NAME = "bccmesh"
#: Prefix of every Redis key of ours (job records, owner indexes, idempotency keys).
KEY_PREFIX = "bccmesh"
#: Dotted name of the job function; enqueued by name so the service never imports the core.
JOB_FUNCTION = "worker.tasks.run_job"
#: Seconds RQ keeps the result of a finished job (ours live in our own records).
RQ_RESULT_TTL_S = 3600
#: Seconds RQ keeps a failed job in its FailedJobRegistry.
RQ_FAILURE_TTL_S = 24 * 3600
#: Read timeout of the API's Redis connections (and their connect timeout), so that a dead
#: Redis is a 503 within a request's patience, never a hang.
REDIS_SOCKET_TIMEOUT_S = 5.0
#: Connect timeout of the workers' and the reapers' Redis connections: a worker retries with
#: backoff anyway (worker.supervisor), so it gives up on a connect early and tries again.
REDIS_CONNECT_TIMEOUT_S = 3.0
#: Read timeout of the reapers' connections: a reap is a handful of short commands, and a
#: reaper that hangs on a half-open connection would stop reaping for everyone.
REAPER_SOCKET_TIMEOUT_S = 10.0
#: Seconds an idle pooled connection may sit before it is PINGed on its next use, so that a
#: connection cut while idle (a Redis restart) is found before a command is lost on it.
REDIS_HEALTH_CHECK_S = 15

# --- API processes -----------------------------------------------------------------------------
#: API processes `bccmesh serve` runs on its one port (uvicorn workers); each has its own event
#: loop, so reads scale with the cores.
API_WORKERS = 1

# --- storage -----------------------------------------------------------------------------------
#: Storage folder when BCCMESH_STORAGE_DIR is unset (relative to the working directory).
STORAGE_DIR = "storage"
#: Bytes read from an upload per chunk while streaming it to storage.
UPLOAD_CHUNK_BYTES = 1 << 20

# --- limits ------------------------------------------------------------------------------------
#: Largest request body (upload or JSON), enforced while reading, chunked bodies too.
MAX_UPLOAD_BYTES = 2 << 30
#: Most voxels of an uploaded volume (from its header, before queuing).
MAX_VOXELS = 512 ** 3
#: Most tetrahedra a job may produce, estimated from the options before queuing; also handed to
#: the core as its own ``max_tets`` guard.
MAX_TETS = 50_000_000
#: Most unfinished (queued or running) jobs per owner.
MAX_ACTIVE_JOBS_PER_OWNER = 8
#: Largest JSON part (the options part of an upload, or a whole JSON submission's options).
MAX_OPTIONS_BYTES = 1 << 20
#: Seconds a reserved job slot (counted against MAX_ACTIVE_JOBS_PER_OWNER while its upload is
#: read) lives without being renewed; a reading upload renews it, so this only bounds how long
#: a crashed API process can hold one.
SLOT_RESERVATION_TTL_S = 120
#: Upper bound of any job's run time in seconds; shorter jobs get a timeout from their size.
JOB_TIMEOUT_S = 6 * 3600
#: Smallest job timeout given to RQ, whatever the estimate.
JOB_TIMEOUT_MIN_S = 120
#: Pessimistic meshing rate (tets per second) used to turn the size estimate into a timeout.
TIMEOUT_TETS_PER_S = 20_000
#: Hours a job (record and files) is kept after it was created.
RETENTION_HOURS = 7 * 24
#: Seconds between two retention sweeps of a worker.
RETENTION_SWEEP_S = 600

# --- size estimate (MAX_TETS before meshing) -----------------------------------------------------
#: Tets per cubic BCC cell (4 per shared face, 3 faces per cell).
TETS_PER_BCC_CELL = 12
#: Tets near the surface per (surface area / h_surface^2): the finest layer and the graded layers
#: above it (2:1 rule) together.
SURFACE_TETS_PER_AREA = 32
#: Surface area of the object as a multiple of its box's surface area: CSG shapes, volumes
#: (porous scans have far more surface than their box).
SURFACE_FACTOR_CSG = 1.0
SURFACE_FACTOR_VOLUME = 4.0

# --- HTTP --------------------------------------------------------------------------------------
#: Retry-After (s) on an unfinished job's GET.
RETRY_AFTER_POLL_S = 1
#: Retry-After (s) on a 429 (too many active jobs).
RETRY_AFTER_BUSY_S = 10
#: Retry-After (s) on a 503 (Redis unreachable).
RETRY_AFTER_UNAVAILABLE_S = 5
#: Page size of GET /v1/jobs, and its largest allowed value.
PAGE_LIMIT = 20
PAGE_LIMIT_MAX = 100
#: Owner of every job when no API keys file is configured (open local mode).
LOCAL_OWNER = "local"
#: Host `bccmesh serve` binds to unless told otherwise (open mode must stay local).
HOST = "127.0.0.1"
PORT = 8000
#: Hours an Idempotency-Key is remembered (capped by the retention).
IDEMPOTENCY_HOURS = 24
#: Longest `field` path in a problem (head and tail kept): deep CSG trees give long paths.
FIELD_MAX_CHARS = 200
#: JSON bodies larger than this are parsed in a helper process: the C JSON parser holds the GIL
#: for the whole document, which would stall every other request of the API process.
PARSE_IN_PROCESS_BYTES = 256 << 10
#: Seconds a client may take to send a request's line and headers (`bccmesh serve`).
HEADER_TIMEOUT_S = 10.0
#: Seconds a request body may pause between two chunks before the request is dropped (408).
BODY_IDLE_TIMEOUT_S = 30.0

# --- worker ------------------------------------------------------------------------------------
#: Seconds between two progress writes to a job record (the core calls back far more often).
PROGRESS_INTERVAL_S = 0.25
#: Seconds between two heartbeats of a worker into the record of its running job.
HEARTBEAT_S = 5
#: A running job without a heartbeat for this long has lost its worker (6 missed beats).
LOST_AFTER_S = 30.0
#: How often each worker and the API try to reap (worst-case detection LOST + INTERVAL = 40 s).
REAPER_INTERVAL_S = 10.0
#: How long SIGTERM waits for the running job (worker) or the requests in flight (API) before
#: handing the job back to the queue or dropping them; below the 10 s that `docker stop` and
#: `bccmesh serve` give a process before SIGKILL.
SHUTDOWN_GRACE_S = 8.0
#: The horse gets SIGALRM at the job's timeout; if it cannot react (stuck in C++), the worker
#: kills it this much later.
TIMEOUT_GRACE_S = 10.0
#: RQ worker registration TTL; also bounds the blocking dequeue, hence how soon a worker notices
#: a Redis that vanished without closing the connection.
WORKER_TTL_S = 60
#: Reconnect backoff of a worker that lost Redis: 0.5 s, 1 s, 2 s, ... at most this.
MAX_RECONNECT_WAIT_S = 10.0
#: Mesh files of a job, the one list of download formats (API, `bccmesh submit`, the job's
#: links): download format -> (file in the job folder, writer format of mesher.write_mesh). One
#: per format of the writers' registry (``mesher.io.writers``, the one list of formats; pure
#: Python, no core), named by ``Writer.download_name`` (formats of several files as one zip); a
#: writer that writes files beside the one it is given lists them too: vtu writes the tets to
#: mesh.vtu and the boundary triangles beside it to mesh_patches.vtu (``vtu_patches``).
def _mesh_files() -> dict[str, tuple[str, str]]:
    from mesher.io.writers import writers

    files = {}
    for name, w in writers().items():
        files[name] = (w.download_name("mesh"), name)
        if name == "vtu":
            files["vtu_patches"] = ("mesh_patches.vtu", "vtu")
    return files


MESH_FILES = _mesh_files()
#: Download formats of a job whose submission names none: the ones the service wrote before the
#: solver writers (msh, msh22, vtu with vtu_patches). Writing every format of MESH_FILES takes
#: many times the meshing, so a job writes only the formats it asks for.
DEFAULT_MESH_FORMATS = ("msh", "msh22", "vtu")


def job_formats(requested=None) -> list[str]:
    """The download formats a job gets for the ones it asked for (None: DEFAULT_MESH_FORMATS):
    those and every other download of the same writers (vtu brings vtu_patches, vtu_patches
    brings vtu), in MESH_FILES order. The requested names must be keys of MESH_FILES."""
    writers_asked = {MESH_FILES[f][1] for f in (DEFAULT_MESH_FORMATS if requested is None
                                                 else requested)}
    return [f for f, (_name, w) in MESH_FILES.items() if w in writers_asked]


STATS_FILE = "stats.json"
#: The bounded 3-D preview extract (mesher.preview) the web page shows.
PREVIEW_FILE = "preview.bin"
