"""Fixtures of the browser tests: a real redis-server, uvicorn and RQ worker (keys for alice and
bob), and a real headless Chromium (Debian's /usr/bin/chromium, driven by Playwright) whose
every request to a host other than 127.0.0.1 is blocked, so the page must work offline."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from tests.support.procs import ApiProc, RedisServer, WorkerProc, clean_env, write_keys_file

KEYS = {"alice": "alice-web-key-0123", "bob": "bob-web-key-4567", "carol": "carol-web-key-89"}
#: Screenshots of each step go here when set (docs/web.md shows them).
SHOTS = os.environ.get("BCCMESH_WEB_SCREENSHOTS")


class Stack:
    def __init__(self, api: ApiProc, storage: Path):
        self.api, self.url, self.storage = api, api.url, storage


@pytest.fixture(scope="session")
def web_redis():
    folder = Path(tempfile.mkdtemp(prefix="bccw-"))
    r = RedisServer(folder, appendfsync="everysec").start()
    yield r
    r.stop()
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def web_stack(web_redis, tmp_path_factory):
    base = tmp_path_factory.mktemp("web")
    keys = write_keys_file(base / "api_keys.txt", KEYS)
    storage = base / "storage"
    env = clean_env(dict(redis_url=web_redis.url, storage_dir=storage, api_keys_file=keys,
                         max_upload_bytes=64 << 20, max_voxels=256 ** 3, max_tets=3_000_000,
                         progress_interval_s=0.05, queue_name="bccmesh-web"))
    api = ApiProc(env, base / "api.log").start()
    worker = WorkerProc(env, base / "worker.log").start()
    yield Stack(api, storage)
    worker.stop()
    api.stop()


@pytest.fixture(scope="session")
def open_stack(web_redis, tmp_path_factory):
    """The API without a keys file: open mode, one local user (no worker needed)."""
    base = tmp_path_factory.mktemp("web-open")
    env = clean_env(dict(redis_url=web_redis.url, storage_dir=base / "storage",
                         queue_name="bccmesh-web-open"))
    api = ApiProc(env, base / "api.log").start()
    yield Stack(api, base / "storage")
    api.stop()


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright
    exe = shutil.which("chromium") or "/usr/bin/chromium"
    assert Path(exe).exists(), "chromium is not installed (.ci/run installs it)"
    with sync_playwright() as p:
        # SwiftShader gives headless Chromium its WebGL on a machine without a GPU
        b = p.chromium.launch(executable_path=exe, args=["--enable-unsafe-swiftshader",
                                                         "--use-angle=swiftshader"])
        yield b
        b.close()


class OfflineContext:
    """A browser context that aborts every request whose host is not 127.0.0.1 (and records
    it), so anything fetched from the internet shows up as a failure."""

    def __init__(self, browser, **kw):
        self.ctx = browser.new_context(viewport={"width": 1200, "height": 900},
                                       accept_downloads=True, **kw)
        self.blocked: list[str] = []
        self.errors: list[str] = []  # uncaught exceptions of the page's scripts
        self.ctx.route("**/*", self._route)

    def _route(self, route):
        url = route.request.url
        host = urlsplit(url).hostname
        if url.startswith(("data:", "blob:")) or host == "127.0.0.1":
            route.continue_()
        else:
            self.blocked.append(url)
            route.abort("internetdisconnected")

    def page(self):
        page = self.ctx.new_page()
        page.on("pageerror", lambda e: self.errors.append(str(e)))
        return page

    def close(self):
        self.ctx.close()


@pytest.fixture
def offline(browser):
    made = []

    def make(**kw):
        c = OfflineContext(browser, **kw)
        made.append(c)
        return c
    yield make
    for c in made:
        c.close()


def shot(page, name: str, **kw) -> None:
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(SHOTS) / f"{name}.png"), **kw)
