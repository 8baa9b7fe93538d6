"""/docs (Swagger UI) and /redoc (ReDoc) render their UI with every request to a host other
than 127.0.0.1 blocked: their scripts and styles are served by the API itself."""
from __future__ import annotations

from tests.web.conftest import shot


def test_swagger_ui_renders_offline(open_stack, offline):
    ctx = offline()
    page = ctx.page()
    page.goto(open_stack.url + "/docs")
    # operations of the API, drawn by the Swagger UI script
    page.wait_for_selector(".swagger-ui .opblock-summary-path", timeout=30_000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    assert any("/v1/jobs" in p for p in paths)
    assert page.locator(".swagger-ui .info .title").inner_text().startswith("bccmesh")
    shot(page, "9-docs")
    assert ctx.blocked == []


def test_redoc_renders_offline(open_stack, offline):
    ctx = offline()
    page = ctx.page()
    page.goto(open_stack.url + "/redoc")
    page.wait_for_selector("h1:has-text('bccmesh')", timeout=30_000)
    # the side menu lists the operations
    page.wait_for_selector("[role=menuitem]:has-text('Submit a job')", timeout=30_000)
    shot(page, "10-redoc")
    assert ctx.blocked == []
