"""Plug-in subcommands of ``bccmesh`` (entry points group ``bccmesh.commands``):

* ``bccmesh serve [--host 127.0.0.1] [--port 8000] [--workers N] [--api-workers N]``: the API
  (uvicorn, N processes on one port) and N workers; without ``BCCMESH_REDIS_URL`` a private ``redis-server`` (append-only file on, under
  the storage folder, on a unix socket) that is stopped on exit;
* ``bccmesh submit INPUT [options] [--wait] [-o OUT] [--server URL] [--key KEY]``: the client
  for CI scripts;
* ``bccmesh keys add OWNER [--file F]``: prints a new API key and stores its SHA-256.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import typing
from pathlib import Path
from typing import Optional

from jobs import defaults as d

# --- serve ---------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_private_redis(storage_dir: Path) -> tuple[subprocess.Popen, str]:
    """A redis-server for this service only: its data (append-only file on) under the storage
    folder, bound to 127.0.0.1 on a free port with a random password, so no other local user
    can reach it."""
    exe = shutil.which("redis-server")
    if exe is None:
        raise SystemExit("bccmesh serve: BCCMESH_REDIS_URL is unset and redis-server is not "
                         "installed; install Redis or point BCCMESH_REDIS_URL at one")
    import secrets

    import redis
    rdir = (storage_dir / "redis").resolve()
    rdir.mkdir(parents=True, exist_ok=True)
    password = secrets.token_hex(16)
    port = _free_port()
    conf = rdir / "redis.conf"
    fd = os.open(conf, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:  # the password stays out of the process list
        f.write(f"requirepass {password}\n")
    args = [exe, str(conf), "--dir", str(rdir), "--appendonly", "yes", "--save", "",
            "--daemonize", "no", "--bind", "127.0.0.1", "--port", str(port),
            "--loglevel", "warning", "--logfile", str(rdir / "redis.log")]
    url = f"redis://:{password}@127.0.0.1:{port}/0"
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while True:
        try:
            redis.Redis.from_url(url, socket_timeout=1).ping()
            return proc, url
        except redis.exceptions.RedisError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                raise SystemExit(f"bccmesh serve: the private redis-server did not start "
                                 f"(see {rdir / 'redis.log'})")
            time.sleep(0.05)


def _stop(procs: list[subprocess.Popen], sig=signal.SIGTERM, grace: float = 10.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(sig)
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def serve(args: argparse.Namespace) -> int:
    import uvicorn

    from jobs.settings import Settings
    settings = Settings()
    storage = Path(settings.storage_dir)
    (storage / "jobs").mkdir(parents=True, exist_ok=True)
    if settings.api_keys_file is None and args.host not in ("127.0.0.1", "localhost", "::1"):
        print("bccmesh serve: warning: no API keys file (BCCMESH_API_KEYS_FILE): the service is "
              f"open to everyone who can reach {args.host}", file=sys.stderr)
    redis_proc = None
    workers: list[subprocess.Popen] = []
    env = dict(os.environ)
    try:
        if not settings.redis_url:
            redis_proc, url = start_private_redis(storage)
            env["BCCMESH_REDIS_URL"] = url
            os.environ["BCCMESH_REDIS_URL"] = url
        env["BCCMESH_STORAGE_DIR"] = str(storage.resolve())
        os.environ["BCCMESH_STORAGE_DIR"] = env["BCCMESH_STORAGE_DIR"]
        for i in range(args.workers):
            workers.append(subprocess.Popen([sys.executable, "-m", "worker.cli"], env=env,
                                            stdin=subprocess.DEVNULL))
        api_workers = args.api_workers if args.api_workers is not None else settings.api_workers
        print(f"bccmesh: API on http://{args.host}:{args.port} ({api_workers} process(es)), "
              f"{args.workers} worker(s)", file=sys.stderr, flush=True)
        from .http_limits import protocol_class
        # more than one API process: uvicorn's supervisor spawns them onto the one listening
        # socket, and each loads the bounded protocol by its import path
        http = (protocol_class(settings.header_timeout_s) if api_workers == 1
                else "service.http_limits:SettingsBoundedProtocol")
        # SIGTERM: requests in flight (an upload) get the workers' grace, then they are dropped
        uvicorn.run("service.app:app_from_env", factory=True, host=args.host, port=args.port,
                    log_level=args.log_level, proxy_headers=False, http=http,
                    timeout_graceful_shutdown=settings.shutdown_grace_s,
                    access_log=args.log_level in ("debug", "info"),
                    workers=api_workers if api_workers > 1 else None)
    finally:
        _stop(workers)
        if redis_proc is not None:
            _stop([redis_proc], grace=10)
    return 0


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, not {text!r}")
    return n


def register_serve(subparsers) -> None:
    p = subparsers.add_parser("serve", help="run the HTTP API and workers",
                              description="Runs the API (uvicorn) and N workers; starts a private "
                              "redis-server when BCCMESH_REDIS_URL is unset.")
    p.add_argument("--host", default=d.HOST, help=f"bind address (default {d.HOST})")
    p.add_argument("--port", type=int, default=d.PORT, help=f"port (default {d.PORT})")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--api-workers", type=_positive_int, default=None, metavar="N",
                   help="API processes on the one port (default BCCMESH_API_WORKERS, else "
                   f"{d.API_WORKERS}); more serve more status reads on more cores")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    p.set_defaults(func=serve)


# --- keys ----------------------------------------------------------------------------------------

def keys_add(args: argparse.Namespace) -> int:
    from .auth import add_key
    path = args.file or os.environ.get("BCCMESH_API_KEYS_FILE")
    if not path:
        print("bccmesh keys add: give --file or set BCCMESH_API_KEYS_FILE", file=sys.stderr)
        return 2
    try:
        key = add_key(Path(path), args.owner)
    except (ValueError, OSError) as e:
        print(f"bccmesh keys add: {e}", file=sys.stderr)
        return 2
    print(key)
    return 0


def register_keys(subparsers) -> None:
    p = subparsers.add_parser("keys", help="manage API keys")
    sub = p.add_subparsers(dest="keys_command", required=True)
    a = sub.add_parser("add", help="print a new key for OWNER and store its SHA-256")
    a.add_argument("owner")
    a.add_argument("--file", default=None, help="keys file (default $BCCMESH_API_KEYS_FILE)")
    a.set_defaults(func=keys_add)


# --- submit --------------------------------------------------------------------------------------

def _option_flags(p: argparse.ArgumentParser) -> list[str]:
    """One flag per MeshOptions field (same names as the HTTP options, `_` -> `-`)."""
    from mesher.options import MeshOptions
    names = []
    g = p.add_argument_group("mesh options (see `bccmesh mesh --help`)")
    for name, f in MeshOptions.model_fields.items():
        flag = "--" + name.replace("_", "-")
        ann = f.annotation
        args = ([ann] if typing.get_origin(ann) is typing.Literal
                else [a for a in typing.get_args(ann) if a is not type(None)] or [ann])
        base = args[0]
        kw: dict = {"dest": f"opt_{name}", "default": None, "help": f.description}
        if base is bool:
            kw["action"] = "store_true"
        elif typing.get_origin(base) is tuple:  # (or label=name pairs: region_names)
            kw["nargs"] = "+" if len(args) > 1 else len(typing.get_args(base))
        elif typing.get_origin(base) is list:
            kw["nargs"] = "+"
        elif typing.get_origin(base) is typing.Literal and len(args) == 1:
            kw["choices"] = list(typing.get_args(base))
        g.add_argument(flag, **kw)
        names.append(name)
    return names


class ClientError(Exception):
    pass


def _problem_text(resp) -> str:
    try:
        body = resp.json()
        return body.get("detail") or body.get("title") or resp.reason_phrase
    except ValueError:
        return f"HTTP {resp.status_code} {resp.reason_phrase}"


def _check(resp, ok=(200, 201, 202)) -> None:
    if resp.status_code not in ok:
        raise ClientError(f"{_problem_text(resp)} (HTTP {resp.status_code})")


def _format_for(out: Path, fmt: Optional[str]) -> str:
    """--format, else the format of the output's extension (a .zip or an unknown one: msh)."""
    from mesher.errors import InputError
    from mesher.io.writers import format_for

    if fmt:
        return fmt
    try:
        return format_for(out)
    except InputError:
        return "msh"


def side_files(fmt: str, out: Path) -> list[tuple[str, Path]]:
    """The other downloads written by the same writer as ``fmt`` when ``fmt`` is its first file
    (vtu: vtu_patches), each with its local name beside ``out``: the job's file name with the
    main file's stem replaced by ``out``'s (``mesh_patches.vtu`` -> ``scan_patches.vtu`` for
    ``-o scan.vtu``), as ``bccmesh mesh`` names them."""
    name, writer = d.MESH_FILES[fmt]
    same = [(f, n) for f, (n, w) in d.MESH_FILES.items() if w == writer]
    if same[0][0] != fmt:
        return []
    ext = "".join(Path(name).suffixes)
    stem = name[: -len(ext)] if ext else name
    local = out.name[: -len(ext)] if out.name.lower().endswith(ext.lower()) else out.stem
    return [(f, out.with_name(local + n[len(stem):])) for f, n in same[1:]]


def submit(args: argparse.Namespace) -> int:
    import httpx2
    options: dict = {}
    if args.options_json:
        text = Path(args.options_json).read_text() if os.path.isfile(args.options_json) else args.options_json
        try:
            options.update(json.loads(text))
        except json.JSONDecodeError as e:
            print(f"bccmesh submit: --options-json: not valid JSON: {e.msg}", file=sys.stderr)
            return 2
    for name in args._option_names:
        v = getattr(args, f"opt_{name}")
        if v is not None and v is not False:
            options[name] = v
    headers = {}
    key = args.key or os.environ.get("BCCMESH_API_KEY")
    if key:
        headers["Authorization"] = f"Bearer {key}"
    if args.idempotency_key:
        headers["Idempotency-Key"] = args.idempotency_key
    src = Path(args.input)
    if not src.is_file():
        print(f"bccmesh submit: {src}: no such file", file=sys.stderr)
        return 2
    wait = args.wait or args.output is not None
    quiet = args.quiet
    # the job writes the format to download (its writer's side files come with it), or the
    # --format asked for; neither: the server's default formats
    fmt = _format_for(Path(args.output), args.format) if args.output is not None else args.format
    formats = [fmt] if fmt else None
    try:
        with httpx2.Client(base_url=args.server, headers=headers, timeout=httpx2.Timeout(60.0)) as c:
            if src.suffix.lower() == ".json":
                try:
                    spec = json.loads(src.read_text())
                except json.JSONDecodeError as e:
                    print(f"bccmesh submit: {src.name}: not valid JSON: {e.msg} at line "
                          f"{e.lineno}", file=sys.stderr)
                    return 2
                body = {"csg": spec, "options": options}
                if formats:
                    body["formats"] = formats
                resp = c.post("/v1/jobs", json=body)
            else:
                resp = _upload(c, src, options, formats, quiet)
            _check(resp)
            job = resp.json()
            if not quiet:
                print(f"job {job['id']} {job['status']}", file=sys.stderr)
            if not wait:
                print(job["id"])
                return 0
            job = _wait(c, job, quiet)
            if job["status"] != "succeeded":
                err = job.get("error") or {}
                detail = err.get("detail") or job["status"]
                print(f"bccmesh submit: job {job['id']} {job['status']}: {detail}", file=sys.stderr)
                return 1
            if args.output is not None:
                out = Path(args.output)
                _download(c, f"/v1/jobs/{job['id']}/mesh", {"format": fmt}, out)
                for side, path in side_files(fmt, out):
                    _download(c, f"/v1/jobs/{job['id']}/mesh", {"format": side}, path)
                if args.stats:
                    _download(c, f"/v1/jobs/{job['id']}/stats", {}, Path(args.stats))
                if not quiet:
                    st = job.get("stats") or {}
                    print(f"wrote {out} ({st.get('n_tets', '?')} tets, "
                          f"{st.get('n_nodes', '?')} nodes)", file=sys.stderr)
            print(job["id"])
            return 0
    except ClientError as e:
        print(f"bccmesh submit: {e}", file=sys.stderr)
        return 1
    except httpx2.HTTPError as e:
        print(f"bccmesh submit: cannot reach {args.server}: {type(e).__name__}", file=sys.stderr)
        return 2


def _upload(c, src: Path, options: dict, formats: Optional[list], quiet: bool):
    size = src.stat().st_size

    class Reader:
        def __init__(self, f):
            self.f, self.sent, self.last = f, 0, 0.0

        def read(self, n=-1):
            b = self.f.read(n if n and n > 0 else d.UPLOAD_CHUNK_BYTES)
            self.sent += len(b)
            now = time.monotonic()
            if not quiet and (now - self.last > 0.5 or not b):
                self.last = now
                print(f"\ruploading {src.name}: {100 * self.sent / max(size, 1):5.1f} %",
                      end="" if b else "\n", file=sys.stderr, flush=True)
            return b

    with open(src, "rb") as f:
        parts = {"volume": (src.name, Reader(f), "application/octet-stream"),
                 "options": (None, json.dumps(options), "application/json")}
        if formats:
            parts["formats"] = (None, json.dumps(formats), "application/json")
        return c.post("/v1/jobs", files=parts)


def _wait(c, job: dict, quiet: bool) -> dict:
    last = None
    pause = 0.2
    while job["status"] in ("queued", "running"):
        time.sleep(pause)
        resp = c.get(f"/v1/jobs/{job['id']}")
        _check(resp, ok=(200,))
        job = resp.json()
        # poll quickly at first, then at the server's Retry-After pace
        pause = min(float(resp.headers.get("Retry-After", 1)), pause * 1.5)
        line = f"{job['status']} {job['progress'].get('stage') or ''} " \
               f"{100 * job['progress'].get('fraction', 0):5.1f} %"
        if not quiet and line != last:
            print("\r" + line.ljust(40), end="", file=sys.stderr, flush=True)
            last = line
    if not quiet and last is not None:
        print(file=sys.stderr)
    return job


def _download(c, url: str, params: dict, out: Path) -> None:
    from mesher.atomic import AtomicWriter

    with c.stream("GET", url, params=params) as resp:
        if resp.status_code != 200:
            resp.read()
            _check(resp, ok=(200,))
        with AtomicWriter(out) as f:
            for chunk in resp.iter_bytes(d.UPLOAD_CHUNK_BYTES):
                f.write(chunk)


def register_submit(subparsers) -> None:
    p = subparsers.add_parser("submit", help="submit a job to a bccmesh server (CI client)",
                              description="Uploads INPUT (a volume file or a CSG .json), shows "
                              "progress, downloads the mesh; exits non-zero when the job fails.")
    p.add_argument("input", help="volume file or CSG spec (.json)")
    p.add_argument("--wait", action="store_true", help="wait until the job is finished")
    p.add_argument("-o", "--output", default=None, help="download the mesh here (implies --wait)")
    p.add_argument("--format", choices=list(d.MESH_FILES), default=None,
                   help="mesh format the job writes and -o downloads (default from the output's "
                        "extension; without -o: the server's default formats; vtu also "
                        "downloads the boundary triangles to <OUT>_patches.vtu; foam and xdmf "
                        "download as a zip)")
    p.add_argument("--stats", default=None, help="also download the statistics JSON here")
    p.add_argument("--server", default=os.environ.get("BCCMESH_SERVER", f"http://{d.HOST}:{d.PORT}"),
                   help="server URL (default $BCCMESH_SERVER or http://127.0.0.1:8000)")
    p.add_argument("--key", default=None, help="API key (default $BCCMESH_API_KEY)")
    p.add_argument("--idempotency-key", default=None, help="Idempotency-Key of the submission")
    p.add_argument("--options-json", default=None, help="options as JSON text or a JSON file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    names = _option_flags(p)
    p.set_defaults(func=submit, _option_names=names)


def register_all(subparsers) -> None:
    """Every ``bccmesh.commands`` entry point (pyproject.toml): the service's own commands and
    ``worker``, which the service reaches only through its entry point, never by import."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="bccmesh.commands"):
        ep.load()(subparsers)


def main(argv: Optional[list[str]] = None) -> int:
    """``python -m service.cli``: the service's subcommands without the mesher's CLI."""
    parser = argparse.ArgumentParser(prog="bccmesh")
    sub = parser.add_subparsers(dest="command", required=True)
    register_all(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
