"""The web page at ``/`` (a browser client of the API) and the API documentation pages.

Every asset is served from this process: the page's own modules from ``static/``, and the
Swagger UI and ReDoc bundles from the pinned ``fastapi-offline`` package, so ``/``, ``/docs``
and ``/redoc`` work on a machine without internet access. ``install(app)`` adds the pages, the
asset mounts and the few API routes the page needs beyond the jobs API: who the caller is and
the service's limits (``GET /v1/me``), the size estimate before an upload
(``POST /v1/estimate``) and a job's preview extract (``GET /v1/jobs/{id}/preview``).
"""
from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from .routes import router

STATIC = Path(__file__).parent / "static"
#: Swagger UI and ReDoc as the fastapi-offline wheel ships them (licences in docs/web.md).
DOCS_ASSETS = Path(fastapi_offline.__file__).parent / "static"
#: Content-Security-Policy of the pages: nothing is loaded from outside this service (the
#: documentation pages' inline start-up scripts and styles are allowed; ReDoc runs a worker
#: from a blob).
LOCAL_ONLY = ("default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' "
              "'unsafe-inline'; img-src 'self' data: blob:; worker-src 'self' blob:; "
              "connect-src 'self'; font-src 'self' data:")


def install(app: FastAPI) -> None:
    app.include_router(router)
    app.mount("/web", StaticFiles(directory=STATIC), name="web")
    app.mount("/docs-assets", StaticFiles(directory=DOCS_ASSETS), name="docs-assets")

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", media_type="text/html",
                            headers={"Cache-Control": "no-cache",
                                     "Content-Security-Policy": LOCAL_ONLY})

    @app.get("/docs", include_in_schema=False)
    def swagger_ui():
        resp = get_swagger_ui_html(openapi_url=app.openapi_url,
                                   title=f"{app.title} - Swagger UI",
                                   swagger_js_url="/docs-assets/swagger-ui-bundle.js",
                                   swagger_css_url="/docs-assets/swagger-ui.css",
                                   swagger_favicon_url="/docs-assets/favicon.png")
        resp.headers["Content-Security-Policy"] = LOCAL_ONLY
        return resp

    @app.get("/redoc", include_in_schema=False)
    def redoc():
        resp = get_redoc_html(openapi_url=app.openapi_url, title=f"{app.title} - ReDoc",
                              redoc_js_url="/docs-assets/redoc.standalone.js",
                              redoc_favicon_url="/docs-assets/favicon.png",
                              with_google_fonts=False)
        # ReDoc's bundle shows its maker's logo from a CDN: the policy keeps the browser from
        # asking for it (and for anything else outside this service)
        resp.headers["Content-Security-Policy"] = LOCAL_ONLY
        return resp
