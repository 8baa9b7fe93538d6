# syntax=docker/dockerfile:1
# bccmesh: one image for the API and the workers (docs/ops.md).
#   docker build -t bccmesh .          docker compose up --scale worker=4
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---- build: compile the C++ core exactly as CI does, then pack it into a wheel --------------
FROM ${PYTHON_IMAGE} AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends build-essential cmake ninja-build make \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
ARG CMAKE_BUILD_PARALLEL_LEVEL=4
ENV CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL}
# The install step of CI (.ci/run -> make test -> make venv): build requirements, then the
# project with its test extras, compiled. tests/ops/test_docker.py keeps the two the same.
RUN make venv
# Same build tree (build/{wheel_tag}), so the wheel reuses the objects compiled above.
RUN .venv/bin/python -m pip wheel --no-build-isolation --no-deps -w /wheels . \
 && cp requirements.lock /wheels/

# ---- runtime: the wheel and the service's run-time dependencies (versions from the lock), as a
# non-root user ------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS runtime
ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PATH=/opt/bccmesh/bin:$PATH \
    BCCMESH_STORAGE_DIR=/data/storage
COPY --from=build /wheels /tmp/wheels
RUN python -m venv /opt/bccmesh \
 && /opt/bccmesh/bin/pip install -c /tmp/wheels/requirements.lock "$(ls /tmp/wheels/bccmesh-*.whl)[service,plot,hdf5]" \
 && rm -rf /tmp/wheels \
 && useradd --system --uid 10001 --user-group --home-dir /home/bccmesh --create-home bccmesh \
 && mkdir -p /data/storage \
 && chown bccmesh:bccmesh /data/storage
# A named volume mounted here starts out owned by bccmesh (Docker copies the directory's owner).
VOLUME ["/data/storage"]
USER bccmesh
WORKDIR /home/bccmesh
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
  CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"]
# The API alone; workers run `bccmesh worker` from the same image (docker-compose.yml).
CMD ["bccmesh", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
