"""The one RQ queue: JSON serializer (no pickled user data), the job function by its dotted name,
explicit timeouts and TTLs; and the one Redis client factory (:func:`connect`). Imported by the
service, so no mesher import here."""
from __future__ import annotations

import redis
from rq import Queue
from rq.command import send_stop_job_command
from rq.exceptions import InvalidJobOperation, NoSuchJobError
from rq.job import Job
from rq.serializers import JSONSerializer

from . import defaults as d


def _client_options(url: str, socket_timeout: float | None, connect_timeout: float) -> dict:
    tcp = {} if url.startswith("unix:") else {"socket_keepalive": True}
    return dict(socket_timeout=socket_timeout, socket_connect_timeout=connect_timeout,
                health_check_interval=d.REDIS_HEALTH_CHECK_S, **tcp)


def connect(url: str, *, socket_timeout: float | None,
            connect_timeout: float = d.REDIS_CONNECT_TIMEOUT_S) -> redis.Redis:
    """The one Redis client of the API, the workers and the reapers, for redis://, rediss:// or
    unix:// URLs (bytes responses, as RQ needs). Each use names its read timeout, since they
    differ for a reason:

    * the API: ``d.REDIS_SOCKET_TIMEOUT_S`` for reads and connects, so a dead Redis is a 503;
    * a worker: ``None``, since RQ blocks in BLPOP for up to the worker TTL and sets its own
      read timeout above it; it gives up a connect after ``d.REDIS_CONNECT_TIMEOUT_S`` and
      retries with backoff;
    * a reaper: ``d.REAPER_SOCKET_TIMEOUT_S``, so a half-open connection cannot stall it.
    """
    return redis.Redis.from_url(url, **_client_options(url, socket_timeout, connect_timeout))


def connect_async(url: str, *, socket_timeout: float | None = d.REDIS_SOCKET_TIMEOUT_S,
                  connect_timeout: float = d.REDIS_SOCKET_TIMEOUT_S):
    """A ``redis.asyncio`` client for the API's reads, so that they never wait on the event
    loop's thread; the same options as :func:`connect`, with the API's timeouts."""
    import redis.asyncio
    return redis.asyncio.Redis.from_url(url, **_client_options(url, socket_timeout,
                                                                connect_timeout))


def queue(r: redis.Redis, name: str = d.QUEUE_NAME) -> Queue:
    return Queue(name, connection=r, serializer=JSONSerializer)


def enqueue(r: redis.Redis, job_id: str, *, timeout_s: int, result_ttl_s: int, failure_ttl_s: int,
            name: str = d.QUEUE_NAME, function: str = d.JOB_FUNCTION) -> Job:
    """Queues ``function(job_id)``; the RQ job id is our job id."""
    return queue(r, name).enqueue(function, job_id, job_id=job_id, job_timeout=timeout_s,
                                  result_ttl=result_ttl_s, failure_ttl=failure_ttl_s,
                                  description=f"bccmesh job {job_id}")


def stop(r: redis.Redis, job_id: str) -> None:
    """Takes a queued job off the queue, or has the worker kill the work horse of a running one."""
    try:
        job = Job.fetch(job_id, connection=r, serializer=JSONSerializer)
    except NoSuchJobError:
        return
    try:
        send_stop_job_command(r, job_id, serializer=JSONSerializer)
    except InvalidJobOperation:  # not executing: still queued (or already done)
        try:
            job.cancel()
        except InvalidJobOperation:
            pass
