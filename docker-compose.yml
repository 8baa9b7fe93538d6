# bccmesh on one machine: Redis (append-only file), the API, and N workers sharing one storage
# volume. `docker compose up -d --scale worker=4`; see docs/ops.md (keys, scaling out over NFS).
name: bccmesh

x-bccmesh: &bccmesh
  image: bccmesh:latest
  build: .
  restart: unless-stopped
  environment: &bccmesh-env
    BCCMESH_REDIS_URL: redis://redis:6379/0
    BCCMESH_STORAGE_DIR: /data/storage
    BCCMESH_API_KEYS_FILE: /run/bccmesh/api_keys
  volumes:
    - storage:/data/storage
    # Lines `owner:sha256-of-key`, written by `bccmesh keys add OWNER --file api_keys`.
    - ${BCCMESH_API_KEYS:-./api_keys}:/run/bccmesh/api_keys:ro
  depends_on:
    redis:
      condition: service_healthy

services:
  redis:
    image: redis:7.2-alpine
    restart: unless-stopped
    # Append-only file, fsync every second: queued jobs and job records survive a restart.
    # noeviction: Redis must refuse writes rather than silently drop queued jobs.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec",
              "--maxmemory-policy", "noeviction", "--save", ""]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  api:
    <<: *bccmesh
    command: ["bccmesh", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
    ports:
      - "${BCCMESH_PORT:-8000}:8000"

  worker:
    <<: *bccmesh
    command: ["bccmesh", "worker"]
    # SIGTERM: the worker finishes its job or puts it back on the queue within this grace.
    stop_signal: SIGTERM
    stop_grace_period: 90s
    environment:
      <<: *bccmesh-env
      BCCMESH_SHUTDOWN_GRACE_S: "60"
    # No HTTP server in a worker: the process itself is the health (it exits on a fatal error
    # and compose restarts it).
    healthcheck:
      disable: true

volumes:
  redis-data:
  storage:
