"""Real processes for the end-to-end tests of the service and of operations: a private
redis-server (a free port of 127.0.0.1 or a unix socket, never the system one on 6379, its
append-only file in its own folder, restartable on the same file), the API (uvicorn, or
`bccmesh serve --workers 0` as the compose file runs it), RQ workers (`python -m worker.cli`, the
way `bccmesh serve` starts them), and the environment they run in."""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx2
import psutil
import redis

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port != 6379:
            return port


def clean_env(settings: dict | None = None, **extra: str) -> dict[str, str]:
    """This process's environment without any BCCMESH_ setting, the checkout on PYTHONPATH, one
    thread per numeric library; then ``settings`` as BCCMESH_<NAME> (None: unset) and ``extra``
    as given."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("BCCMESH_")}
    env.update(PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    for k, v in (settings or {}).items():
        if v is not None:
            env[f"BCCMESH_{k.upper()}"] = str(v)
    env.update(extra)
    return env


def write_keys_file(path: Path, keys: dict[str, str]) -> Path:
    """A BCCMESH_API_KEYS_FILE: one ``owner:sha256-of-key`` line per owner."""
    path.write_text("# test owners\n" + "".join(
        f"{o}:{hashlib.sha256(k.encode()).hexdigest()}\n" for o, k in keys.items()))
    return path


def terminate(proc: subprocess.Popen | None, sig: int = signal.SIGTERM, grace_s: float = 10) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class RedisServer:
    def __init__(self, workdir: Path, unix_socket: bool = False, appendfsync: str = "always"):
        self.dir = Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.sock = self.dir / "redis.sock" if unix_socket else None
        self.port = free_port()
        self.appendfsync = appendfsync
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        if self.sock is not None:
            return f"unix://{self.sock}"
        return f"redis://127.0.0.1:{self.port}/0"

    def client(self) -> redis.Redis:
        return redis.Redis.from_url(self.url, socket_timeout=5, decode_responses=True)

    def start(self) -> "RedisServer":
        exe = shutil.which("redis-server")
        assert exe, "redis-server is not installed (.ci/run installs it)"
        self.proc = subprocess.Popen(
            [exe, *(["--port", "0", "--unixsocket", str(self.sock), "--unixsocketperm", "700"]
                    if self.sock is not None else ["--port", str(self.port), "--bind", "127.0.0.1"]),
             "--dir", str(self.dir),
             "--appendonly", "yes", "--appendfsync", self.appendfsync, "--save", "",
             "--maxmemory-policy", "noeviction", "--daemonize", "no", "--logfile",
             str(self.dir / "redis.log")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 15
        while True:
            try:
                if self.client().ping():
                    return self
            except redis.exceptions.ConnectionError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("redis-server did not start: "
                                   + (self.dir / "redis.log").read_text()[-2000:])
            time.sleep(0.05)

    def stop(self) -> None:
        """SIGTERM: redis-server flushes the append-only file and exits; start() again reads it."""
        terminate(self.proc)
        self.proc = None

    def kill(self) -> None:
        """SIGKILL: no shutdown at all; with ``appendfsync always`` the append-only file holds
        every write it acknowledged, and start() again reads it."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.proc = None


class LoggedProc:
    """A child process of this checkout with its output in a log file."""

    def __init__(self, argv: list[str], env: dict[str, str], log_path: Path):
        self.argv, self.env, self.log_path = argv, env, Path(log_path)
        self.proc: subprocess.Popen | None = None
        self._log = None

    def start(self):
        self._log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(self.argv, env=self.env, cwd=ROOT, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        return self

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_lines(self) -> list[str]:
        return self.log_path.read_text(errors="replace").splitlines()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def stop(self) -> None:
        terminate(self.proc)
        self._close_log()


class ApiProc(LoggedProc):
    """The API on a free port: uvicorn running ``service.app:app_from_env``, or with
    ``serve=True`` ``bccmesh serve --workers 0`` (the API alone, as the compose file runs it)."""

    def __init__(self, env: dict[str, str], log_path: Path, serve: bool = False):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        if serve:
            argv = [str(Path(sys.executable).with_name("bccmesh")), "serve", "--workers", "0",
                    "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"]
        else:
            argv = [sys.executable, "-m", "uvicorn", "--factory", "service.app:app_from_env",
                    "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"]
        super().__init__(argv, env, log_path)

    def start(self) -> "ApiProc":
        super().start()
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx2.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return self
            except httpx2.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("the API did not start: " + self.log_path.read_text()[-3000:])
            time.sleep(0.1)


class WorkerProc(LoggedProc):
    """``bccmesh worker [--name NAME]`` (as ``python -m worker.cli``)."""

    def __init__(self, env: dict[str, str], log_path: Path, name: str | None = None):
        self.name = name
        super().__init__([sys.executable, "-m", "worker.cli", *(["--name", name] if name else [])],
                         env, log_path)

    def horse_pids(self) -> list[int]:
        try:
            return [c.pid for c in psutil.Process(self.pid).children()]
        except psutil.NoSuchProcess:
            return []

    def stop(self) -> None:
        """SIGINT (RQ's warm shutdown) and a few seconds; then the horses and the worker are
        killed."""
        if self.alive():
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                pass
        if self.alive():
            for pid in self.horse_pids():
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            self.proc.kill()
            self.proc.wait()
        self._close_log()
