"""The page at / in a real headless Chromium against real API, worker and Redis processes,
with the network to anything but 127.0.0.1 blocked."""
from __future__ import annotations

import io
import json
import re
import time

import httpx2
import numpy as np
import pytest
from PIL import Image

from mesher import preview
from tests.support.specs import SPHERE
from tests.web.conftest import KEYS, shot

BEREA_OPTS = {"threshold": "127", "phase": "below", "h_max": "16", "h_min": "8"}


def sign_in(page, url: str, owner: str) -> None:
    page.goto(url + "/")
    page.wait_for_selector("#signin-form", state="visible")
    page.fill("#key", KEYS[owner])
    page.click("#signin-form button[type=submit]")
    page.wait_for_selector(f"#who:has-text('signed in as {owner}')")


def api(stack, owner: str) -> httpx2.Client:
    return httpx2.Client(base_url=stack.url, timeout=30,
                         headers={"Authorization": f"Bearer {KEYS[owner]}"})


def canvas_pixels(page) -> np.ndarray:
    png = page.locator("#gl").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_sign_in_upload_result_preview_download(stack_and_job):
    """The whole round: sign-in, upload berea_128.tif with a threshold, watch it succeed, the
    statistics table and plots, the 3-D preview drawing, the msh download."""
    page, stack, job, ctx = stack_and_job
    stats = job["stats"]
    # the Table III row holds the job's own numbers
    table = page.locator("#table-iii")
    heads = table.locator("th").all_inner_texts()
    assert heads[:6] == ["Voxel size", "V", "Volume fraction", "n_tet", "mean q", "mean D"]
    cells = table.locator("td").all_inner_texts()
    assert cells[3] == f"{stats['n_tets']:,}"
    assert float(cells[4]) == pytest.approx(stats["table_iii"]["mean_q"], abs=1e-4)
    assert float(cells[1]) == pytest.approx(stats["table_iii"]["volume"], rel=1e-4)
    # three histograms, their bars the non-empty bins of the statistics
    figs = page.locator("#plots figure")
    assert figs.count() == 3
    for i, key in enumerate(["quality", "dihedral_deg", "diameter"]):
        bars = figs.nth(i).locator("rect").count()
        assert bars == sum(1 for c in stats[key]["histogram"]["counts"] if c > 0) > 0
    shot(page.locator("#result"), "4-result")

    # the 3-D preview draws: many colours, most of the canvas not background
    page.click("#preview-btn")
    page.wait_for_selector("#viewer", state="visible")
    page.wait_for_selector("#gl[data-triangles]")
    assert int(page.get_attribute("#gl", "data-triangles")) > 0
    px = canvas_pixels(page)
    not_white = np.any(px < 245, axis=2).mean()
    colours = len(np.unique(px.reshape(-1, 3), axis=0))
    assert not_white > 0.10 and colours > 50, (not_white, colours)
    info = page.inner_text("#preview-info")
    assert "extract" in info
    shot(page.locator("#result"), "5-preview")
    # the clip plane: the middle plane's tets are drawn, coloured by q
    n_planes = int(page.get_attribute("#clip", "max"))
    assert n_planes >= 3
    page.locator("#clip").fill(str(n_planes // 2 + 1))
    page.wait_for_selector("#clip-text:has-text('tets')")
    px2 = canvas_pixels(page)
    assert np.any(px2 != px), "the clip plane changed nothing"
    shot(page.locator("#viewer"), "6-clip")
    # rotate by dragging: the picture changes
    box = page.locator("#gl").bounding_box()
    page.mouse.move(box["x"] + 300, box["y"] + 200)
    page.mouse.down()
    page.mouse.move(box["x"] + 420, box["y"] + 260, steps=5)
    page.mouse.up()
    px3 = canvas_pixels(page)
    assert np.any(px3 != px2)
    # the wheel zooms in: more of the canvas is drawn
    page.mouse.wheel(0, -600)
    px4 = canvas_pixels(page)
    assert np.any(px4 < 245, axis=2).mean() > np.any(px3 < 245, axis=2).mean()
    # colour by region: the legend names the job's regions and the picture changes
    page.select_option("#colour-by", "region")
    legend = page.inner_text("#legend")
    assert all(name in legend for name in job["stats"]["regions"]), legend
    assert np.any(canvas_pixels(page) != px4)

    # the msh download is the API's file, byte for byte
    with page.expect_download() as dl:
        page.click("#downloads button[data-format=msh]")
    path = dl.value.path()
    with api(stack, "alice") as c:
        ref = c.get(f"/v1/jobs/{job['id']}/mesh?format=msh")
    assert open(path, "rb").read() == ref.content
    assert ref.content.startswith(b"$MeshFormat\n4.1")
    assert dl.value.suggested_filename == "berea_128.msh"
    # every format of the job has a button
    fmts = page.locator("#downloads button[data-format]").evaluate_all(
        "els => els.map(e => e.dataset.format)")
    assert fmts == list(job["links"]["mesh"])
    # a side file keeps the API's name, with the input's name for the job id
    with page.expect_download() as dl:
        page.click("#downloads button[data-format=vtu_patches]")
    assert dl.value.suggested_filename == "berea_128_patches.vtu"
    assert ctx.blocked == [] and ctx.errors == []


@pytest.fixture(scope="module")
def stack_and_job(web_stack, browser, ct_dir):
    """Alice signs in, drops berea_128.tif, sets a threshold and submits; the page shows the
    job until it succeeds (module scope: later tests look at the same page)."""
    from tests.web.conftest import OfflineContext
    ctx = OfflineContext(browser)
    page = ctx.page()
    page.goto(web_stack.url + "/")
    page.wait_for_selector("#signin-form", state="visible")
    shot(page, "1-sign-in")
    page.fill("#key", "not-a-key")
    page.click("#signin-form button[type=submit]")
    page.wait_for_selector("#signin-error:has-text('not valid')")
    page.fill("#key", KEYS["alice"])
    page.click("#signin-form button[type=submit]")
    page.wait_for_selector("#who:has-text('signed in as alice')")
    assert page.evaluate("sessionStorage.getItem('bccmesh.key')") == KEYS["alice"]
    assert page.evaluate("localStorage.length") == 0

    page.set_input_files("#file", str(ct_dir / "berea_128.tif"))
    page.wait_for_selector("#file-facts td:has-text('128 × 128 × 128')")
    facts = page.inner_text("#file-facts")
    assert "uint8" in facts and "tiff" in facts
    for name, value in BEREA_OPTS.items():
        page.fill(f"#opt-{name}", value) if name != "phase" else page.select_option("#opt-phase", value)
    page.wait_for_selector("#estimate:has-text('Estimate')")
    with api(web_stack, "alice") as c:
        est = c.post("/v1/estimate", json={"shape": [128, 128, 128], "options": {
            "threshold": 127, "phase": "below", "h_max": 16, "h_min": 8}}).json()
    assert f"about {est['estimated_tets']:,} tets" in page.inner_text("#estimate")
    shot(page, "2-submit", full_page=True)

    page.click("#submit-btn")
    page.wait_for_selector("#upload-text:has-text('uploaded')")
    assert page.evaluate("document.querySelector('#upload').value") == 1
    row = page.locator("#job-table tbody tr[data-id]").first
    job_id = row.get_attribute("data-id")
    assert re.fullmatch(r"[0-9a-f]{32}", job_id)
    seen = set()
    deadline = time.monotonic() + 180
    while True:
        status = page.locator(f"#job-table tr[data-id='{job_id}']").get_attribute("data-status")
        seen.add(status)
        if status in ("succeeded", "failed", "canceled"):
            break
        assert time.monotonic() < deadline, seen
        time.sleep(0.2)
    assert status == "succeeded", page.inner_text("#job-table")
    with api(web_stack, "alice") as c:
        job = c.get(f"/v1/jobs/{job_id}").json()
        # the preview extract was ready when the job succeeded, within its bound
        pv = c.get(f"/v1/jobs/{job_id}/preview")
        assert pv.status_code == 200 and len(pv.content) <= preview.DEFAULT_BUDGET_BYTES
        header, arrays = preview.read(pv.content)
        assert header["n_tets"] == job["stats"]["n_tets"]
    assert job["estimated_tets"] == est["estimated_tets"]
    page.wait_for_selector("#table-iii td")
    # the list shows the job's real tet count once it succeeded
    page.wait_for_selector(f"#job-table tr[data-id='{job_id}'] td:has-text('{job['stats']['n_tets']:,}')")
    yield page, web_stack, job, ctx
    ctx.close()


def test_csg_error_names_the_field(stack_and_job):
    page, stack, job, ctx = stack_and_job
    page.click(".tabs button[data-tab=csg]")
    bad = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
           "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": -0.3}}}
    page.fill("#csg", json.dumps(bad))
    page.click("#submit-btn")
    err = page.locator("[data-field-error=csg]")
    err.wait_for(state="visible")
    assert "csg.shape.sphere.radius" in err.inner_text()
    shot(page.locator("#tab-csg"), "7-csg-error")
    # an option out of its bounds is shown next to that option
    page.fill("#csg", json.dumps({**bad, "shape": {"sphere": {"center": [0.5, 0.5, 0.5],
                                                              "radius": 0.3}}}))
    page.fill("#opt-h_max", "-1")
    page.click("#submit-btn")
    opt = page.locator(".opt[data-field='options.h_max'] .error")
    opt.wait_for(state="visible")
    assert opt.inner_text().startswith("options.h_max:")
    assert page.locator(".opt.invalid").count() == 1
    # a limit the options would break is shown before submitting, naming the limit
    page.fill("#opt-h_max", "0.002")
    page.fill("#opt-h_min", "0.002")
    page.wait_for_selector("#estimate:has-text('MAX_TETS')")
    assert "Limit exceeded (413)" in page.inner_text("#estimate")
    page.fill("#opt-h_max", "")
    page.fill("#opt-h_min", "")
    with api(stack, "alice") as c:
        assert c.get("/v1/jobs").json()["total"] == 1  # neither bad submission made a job
    assert ctx.blocked == [] and ctx.errors == []


def test_second_user_sees_only_their_jobs(stack_and_job, offline):
    page, stack, job, _ = stack_and_job
    ctx = offline()
    bob = ctx.page()
    sign_in(bob, stack.url, "bob")
    bob.wait_for_selector("#jobs-empty", state="visible")
    assert bob.locator("#job-table tbody tr").count() == 0
    assert job["id"] not in bob.content()
    # and alice's page still lists it
    assert page.locator(f"#job-table tr[data-id='{job['id']}']").count() == 1
    shot(bob, "8-second-user")
    assert ctx.blocked == [] and ctx.errors == []


def test_open_mode_needs_no_key(open_stack, offline):
    ctx = offline()
    page = ctx.page()
    page.goto(open_stack.url + "/")
    page.wait_for_selector("#who:has-text('open mode')")
    assert page.locator("#signin").is_hidden()
    assert page.locator("#app").is_visible()
    assert ctx.blocked == [] and ctx.errors == []


def test_options_form_is_the_mesh_options_schema(web_stack, offline):
    """Every MeshOptions field has its input, with the schema's default and help text."""
    from mesher.options import MeshOptions
    ctx = offline()
    page = ctx.page()
    sign_in(page, web_stack.url, "alice")
    rows = page.locator("#options .opt")
    names = rows.evaluate_all("els => els.map(e => e.dataset.field)")
    assert names == [f"options.{n}" for n in MeshOptions.model_fields]
    help_grading = page.inner_text(".opt[data-field='options.grading'] .help")
    assert MeshOptions.model_fields["grading"].description in help_grading and "≥ 0" in help_grading
    assert page.get_attribute("#opt-smooth_iterations", "max") == "100"
    assert page.get_attribute("#opt-grading", "placeholder") == "1"
    assert page.input_value("#opt-orientation") == "aligned"


def test_cancel_and_delete_from_the_list(stack_and_job):
    """A larger CSG job is seen running with its progress, canceled with its row's button, then
    deleted; the API agrees at each step."""
    page, stack, job, ctx = stack_and_job
    page.click(".tabs button[data-tab=csg]")
    page.fill("#csg", json.dumps(SPHERE))
    page.fill("#opt-h_max", "0.1")
    page.fill("#opt-h_min", "0.01")
    page.fill("#opt-smooth_iterations", "100")  # long enough to be seen running
    page.click("#submit-btn")
    page.locator("#job-table tr[data-id]").nth(1).wait_for()
    row = page.locator("#job-table tr[data-id]").first
    jid = row.get_attribute("data-id")
    assert jid != job["id"]
    page.wait_for_selector(f"#job-table tr[data-id='{jid}'][data-status=running]", timeout=60_000)
    assert "(est.)" in row.inner_text()
    shot(page.locator("#jobs"), "3-running")
    row.locator("button.cancel").click()
    page.wait_for_selector(f"#job-table tr[data-id='{jid}'][data-status=canceled]")
    with api(stack, "alice") as c:
        assert c.get(f"/v1/jobs/{jid}").json()["status"] == "canceled"
    page.locator(f"#job-table tr[data-id='{jid}'] button.delete").click()
    page.locator(f"#job-table tr[data-id='{jid}']").wait_for(state="detached")
    with api(stack, "alice") as c:
        assert c.get(f"/v1/jobs/{jid}").status_code == 404
    page.fill("#opt-h_max", "")
    page.fill("#opt-h_min", "")
    page.fill("#opt-smooth_iterations", "")
    assert ctx.blocked == [] and ctx.errors == []


def test_upload_progress_and_a_refusal_after_upload(web_stack, offline, ct_dir):
    """On a slow link the progress bar moves through the upload; the API's refusal of the
    options afterwards is shown as its problem."""
    ctx = offline()
    page = ctx.page()
    sign_in(page, web_stack.url, "bob")
    cdp = ctx.ctx.new_cdp_session(page)
    cdp.send("Network.enable")
    cdp.send("Network.emulateNetworkConditions", {"offline": False, "latency": 0,
                                                  "downloadThroughput": -1,
                                                  "uploadThroughput": 600_000})
    src = ct_dir / "soil_100x128x128.npy"
    page.set_input_files("#file", str(src))
    page.wait_for_selector("#file-facts td:has-text('100 × 128 × 128')")
    page.fill("#opt-threshold", "100")  # no phase: refused by MeshOptions
    page.click("#submit-btn")
    seen = []
    deadline = time.monotonic() + 60
    while not page.inner_text("#submit-error"):
        seen.append(page.evaluate("document.querySelector('#upload').value"))
        assert time.monotonic() < deadline, seen
        time.sleep(0.1)
    partial = [v for v in seen if 0 < v < 1]
    assert len(set(partial)) >= 3, seen  # bytes of a 1.6 MB file went out in steps
    err = page.inner_text("#submit-error")
    assert err.startswith("Invalid input (422)") and "threshold needs phase" in err
    with api(web_stack, "bob") as c:
        assert c.get("/v1/jobs").json()["total"] == 0
    assert ctx.blocked == [] and ctx.errors == []


def test_the_page_asks_for_the_formats_ticked(web_stack, offline):
    """The format boxes start at the service's default; a CSG job with only inp ticked writes
    inp alone, and the page offers exactly that download."""
    ctx = offline()
    page = ctx.page()
    sign_in(page, web_stack.url, "carol")
    boxes = page.locator("#mesh-formats input[type=checkbox]")
    ticked = boxes.evaluate_all("els => els.filter(e => e.checked).map(e => e.value)")
    assert ticked == ["msh", "msh22", "vtu"]
    for f in boxes.evaluate_all("els => els.map(e => e.value)"):
        page.set_checked(f"#mesh-formats input[value={f}]", f == "inp")
    page.click(".tabs button[data-tab=csg]")
    page.fill("#csg", json.dumps(SPHERE))
    page.fill("#opt-h_max", "0.25")
    page.fill("#opt-h_min", "0.1")
    page.click("#submit-btn")
    row = page.locator("#job-table tbody tr[data-id]").first
    row.wait_for()
    jid = row.get_attribute("data-id")
    page.wait_for_selector(f"#job-table tr[data-id='{jid}'][data-status=succeeded]",
                           timeout=60_000)
    page.wait_for_selector("#downloads button[data-format]")
    fmts = page.locator("#downloads button[data-format]").evaluate_all(
        "els => els.map(e => e.dataset.format)")
    assert fmts == ["inp"]
    with api(web_stack, "carol") as c:
        job = c.get(f"/v1/jobs/{jid}").json()
    assert job["formats"] == ["inp"]
    # nothing ticked: the API's refusal is shown beside the boxes, no job is made
    page.set_checked("#mesh-formats input[value=inp]", False)
    page.click("#submit-btn")
    err = page.locator("[data-field-error=formats]")
    err.wait_for(state="visible")
    assert "formats" in err.inner_text()
    with api(web_stack, "carol") as c:
        assert c.get("/v1/jobs").json()["total"] == 1
    assert ctx.blocked == [] and ctx.errors == []
