"""The deployment files, read as Docker and compose would read them (no Docker engine is needed):
the compose file names the services and volumes of docs/ops.md, and the image installs the project
with the very commands CI runs."""
from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _mounts(service: dict) -> list[tuple[str, str, str]]:
    """(source, target, mode) of each short-syntax volume entry."""
    out = []
    for entry in service.get("volumes", []):
        parts = entry.rsplit(":", 2)  # the source may hold ${VAR:-default}
        if len(parts) == 3 and parts[2] not in ("ro", "rw") and not parts[2].startswith("/"):
            parts = entry.rsplit(":", 1)
        if len(parts) == 3 and parts[2].startswith("/"):
            parts = [":".join(parts[:2]), parts[2]]
        mode = parts[2] if len(parts) > 2 else "rw"
        out.append((parts[0], parts[1], mode))
    return out


def test_compose_names_redis_api_worker_and_their_volumes():
    doc = _compose()
    services = doc["services"]
    assert {"redis", "api", "worker"} <= set(services)
    named_volumes = set(doc.get("volumes") or {})

    redis = services["redis"]
    command = redis["command"]
    assert command[command.index("--appendonly") + 1] == "yes"
    redis_data = [(s, t) for s, t, _ in _mounts(redis) if t == "/data"]
    assert redis_data and redis_data[0][0] in named_volumes, "append-only file on a named volume"

    storage = {}
    for name in ("api", "worker"):
        svc = services[name]
        env = svc["environment"]
        mounts = {t: (s, m) for s, t, m in _mounts(svc)}
        storage_dir = env["BCCMESH_STORAGE_DIR"]
        source, mode = mounts[storage_dir]
        assert source in named_volumes and mode == "rw"
        storage[name] = source
        keys_source, keys_mode = mounts[env["BCCMESH_API_KEYS_FILE"]]
        assert keys_mode == "ro", f"{name}: the API keys file is mounted read-only"
        assert env["BCCMESH_REDIS_URL"].startswith("redis://redis:")
        assert svc["depends_on"]["redis"]["condition"] == "service_healthy"
    assert storage["api"] == storage["worker"], "API and workers share one storage volume"

    worker = services["worker"]
    # `--scale worker=N` needs a service without a fixed name or host port.
    assert "container_name" not in worker and "ports" not in worker
    assert worker["command"][:2] == ["bccmesh", "worker"]
    assert services["api"]["ports"]


def _stages(dockerfile: str) -> list[list[str]]:
    """Instructions (continuation lines joined) grouped by FROM stage."""
    text = re.sub(r"\\\n", " ", dockerfile)
    stages: list[list[str]] = []
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.upper().startswith("FROM "):
            stages.append([])
        if stages:
            stages[-1].append(line)
    return stages


def _dry_run(target: str) -> list[str]:
    """The commands `make TARGET` would run from a clean checkout (nothing built yet)."""
    out = subprocess.run(["make", "-n", "-B", target, "VENV=/nonexistent/venv"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    return [line.strip() for line in out.splitlines() if line.strip()]


def _ci_make_targets() -> list[str]:
    targets = []
    for line in (ROOT / ".ci" / "run").read_text().splitlines():
        words = shlex.split(line, comments=True)
        if words[:1] == ["make"]:
            targets += [w for w in words[1:] if not w.startswith("-") and "=" not in w]
    return targets


def test_dockerfile_is_multistage_with_the_ci_install_step():
    stages = _stages((ROOT / "Dockerfile").read_text())
    assert len(stages) >= 2, "a build stage and a runtime stage"
    build, runtime = stages[0], stages[-1]

    # The image's install step: the make targets its build stage runs ...
    docker_targets = []
    for instr in build:
        if instr.upper().startswith("RUN "):
            words = shlex.split(instr[4:])
            if words[:1] == ["make"]:
                docker_targets += [w for w in words[1:] if not w.startswith("-")]
    assert docker_targets, "the build stage installs through the Makefile"
    ci_targets = _ci_make_targets()
    assert ci_targets, ".ci/run runs make"
    ci_commands = [c for t in ci_targets for c in _dry_run(t)]
    docker_commands = [c for t in docker_targets for c in _dry_run(t)]
    ci_installs = [c for c in ci_commands if " pip install" in c]
    docker_installs = [c for c in docker_commands if " pip install" in c]
    # ... are exactly CI's install commands, in the same order.
    assert docker_installs and docker_installs == ci_installs
    assert any("-e" in c.split() and ".[test]" in c for c in docker_installs)
    # The core is compiled into a wheel there, and only the wheel reaches the runtime stage.
    assert any(i.startswith("RUN") and "pip wheel" in i for i in build)
    copies = [i for i in runtime if i.upper().startswith("COPY")]
    assert copies and all("--from=build" in c for c in copies)
    assert not any("make " in i for i in runtime), "no compiler tool chain at run time"

    users = [i.split()[1] for i in runtime if i.upper().startswith("USER ")]
    assert users and users[-1] not in ("root", "0"), "runs as a non-root user"
    health = [i for i in runtime if i.upper().startswith("HEALTHCHECK ")]
    assert health and "/healthz" in health[0]


def test_dockerignore_keeps_build_products_out_of_the_context():
    ignored = {line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
               if line.strip() and not line.startswith("#")}
    assert {".git", ".venv", "build", "storage"} <= ignored
