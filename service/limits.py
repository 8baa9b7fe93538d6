"""Limits checked before a job is queued, the size estimate behind MAX_TETS and the timeout, and
the per-owner job slots behind MAX_ACTIVE_JOBS_PER_OWNER.

The estimate models a graded BCC mesh (paper §3.1-3.2): the bulk of the box at the coarsest
size h_max (12 tets per cubic cell of edge h_max), plus the surface region at h_surface and the
graded layers above it, with the object's surface area guessed from its box. It is a guard that
refuses absurd requests at once; the core enforces ``max_tets`` exactly while it refines.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import redis

from mesher.options import MeshOptions
from mesher.sizing import resolve_sizes
from jobs import records

from jobs import defaults as d


#: Estimates are clipped here (absurd sizes must not overflow).
ESTIMATE_CAP = 10 ** 18


def padded_extent(extent: Sequence[float], opts: MeshOptions) -> list[float]:
    """The box extent after the channel set-up pads it with inlet and outlet sections."""
    ext = list(extent)
    if opts.inlet_length or opts.outlet_length:
        axis = opts.flow_axis or ("y" if opts.orientation == "rotated" else "x")
        ext["xyz".index(axis)] += opts.inlet_length + opts.outlet_length
    return ext


def estimate_tets(extent: Sequence[float], opts: MeshOptions, *, voxel: Optional[float],
                  surface_factor: float) -> int:
    # the sizes the mesher will give the core: defaults from the sample's box, before padding
    sizes = resolve_sizes(extent, voxel, h_max=opts.h_max, h_min=opts.h_min,
                          h_surface=opts.h_surface)
    h_max, h_min = sizes["h_max"], sizes["h_min"]
    h_s = max(sizes["h_surface"], h_min)  # the core refines no surface tet below h_min
    ext = padded_extent(extent, opts)
    volume = ext[0] * ext[1] * ext[2]
    box_area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    try:
        n_bulk = d.TETS_PER_BCC_CELL * volume / h_max ** 3
        n_surface = d.SURFACE_TETS_PER_AREA * surface_factor * box_area / h_s ** 2
        # never more than the box filled at h_surface
        n_full = d.TETS_PER_BCC_CELL * volume / h_s ** 3
        n = max(n_bulk, min(n_bulk + n_surface, n_full))
    except (ZeroDivisionError, OverflowError):  # sizes so small that the powers underflow
        return ESTIMATE_CAP
    return int(math.ceil(n)) if math.isfinite(n) and n < ESTIMATE_CAP else ESTIMATE_CAP


def timeout_for(estimated_tets: int, cap_s: int) -> int:
    t = d.JOB_TIMEOUT_MIN_S + estimated_tets / d.TIMEOUT_TETS_PER_S
    return int(min(cap_s, math.ceil(t)))


def volume_extent(shape: Sequence[int], opts: MeshOptions) -> tuple[list[float], float]:
    """Physical extent (x, y, z) and voxel size of a volume of shape (Z, Y, X) after the crop."""
    nz, ny, nx = (int(s) for s in shape[:3])
    if opts.crop is not None:
        z0, z1, y0, y1, x0, x1 = opts.crop
        nz, ny, nx = (max(0, min(b, n) - max(a, 0)) for (a, b), n in
                      zip(((z0, z1), (y0, y1), (x0, x1)), (nz, ny, nx)))
    sx, sy, sz = opts.spacing or (1.0, 1.0, 1.0)
    return [nx * sx, ny * sy, nz * sz], min(sx, sy, sz)


# --- job slots ----------------------------------------------------------------------------------
#
# A submission takes a slot before its body is read, so that concurrent uploads of one owner
# cannot all pass a count made before any of them was recorded. A slot is a reservation (sorted
# set, score = expiry) until the job's record joins the owner's active set. One Lua script counts
# and reserves, so no two requests see the same count.

def reservations_key(owner: str) -> str:
    return f"{records.PREFIX}:owner:{owner}:reserved"


# KEYS[1] the owner's active set, KEYS[2] the owner's reservations. ARGV[1] job hash prefix,
# ARGV[2] the limit, ARGV[3] reservation lifetime (s), ARGV[4] the job id, ARGV[5...] the active
# statuses. Stale members of the active set (finished, removed) are dropped as they are met.
# Returns 1 when the slot was reserved, 0 when the owner has no slot left.
_RESERVE = """
local t = redis.call('TIME')
local now = tonumber(t[1]) + tonumber(t[2]) / 1e6
redis.call('ZREMRANGEBYSCORE', KEYS[2], '-inf', now)
local active = {}
for i = 5, #ARGV do active[ARGV[i]] = true end
local n = 0
for _, id in ipairs(redis.call('SMEMBERS', KEYS[1])) do
  local s = redis.call('HGET', ARGV[1] .. id, 'status')
  if s and active[s] then n = n + 1 else redis.call('SREM', KEYS[1], id) end
end
for _, id in ipairs(redis.call('ZRANGE', KEYS[2], 0, -1)) do
  if redis.call('SISMEMBER', KEYS[1], id) == 0 then n = n + 1 end
end
if n >= tonumber(ARGV[2]) then return 0 end
redis.call('ZADD', KEYS[2], now + tonumber(ARGV[3]), ARGV[4])
redis.call('EXPIRE', KEYS[2], math.ceil(tonumber(ARGV[3])) + 1)
return 1
"""

_RENEW = """
local t = redis.call('TIME')
local until_ = tonumber(t[1]) + tonumber(t[2]) / 1e6 + tonumber(ARGV[1])
if redis.call('ZADD', KEYS[1], 'XX', 'CH', until_, ARGV[2]) == 1 then
  redis.call('EXPIRE', KEYS[1], math.ceil(tonumber(ARGV[1])) + 1)
end
return 1
"""


def reserve_slot(r: redis.Redis, owner: str, job_id: str, limit: int,
                 ttl_s: float = d.SLOT_RESERVATION_TTL_S) -> bool:
    """Reserves one of the owner's ``limit`` job slots for ``job_id``; False when none is left."""
    return bool(r.eval(_RESERVE, 2, records.owner_active_key(owner), reservations_key(owner),
                       records.job_key(""), limit, ttl_s, job_id, *records.ACTIVE))


def renew_slot(r: redis.Redis, owner: str, job_id: str,
               ttl_s: float = d.SLOT_RESERVATION_TTL_S) -> None:
    """Extends a reservation while its upload is still arriving."""
    r.eval(_RENEW, 1, reservations_key(owner), ttl_s, job_id)


def release_slot(r: redis.Redis, owner: str, job_id: str) -> None:
    """Ends the reservation: the job is recorded (its record holds the slot now) or refused."""
    r.zrem(reservations_key(owner), job_id)
