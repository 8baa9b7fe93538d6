"""Fuzzing the API as a real client would: schemathesis generates requests from the OpenAPI
document (openapi/openapi.json) and sends them to the live server (`bccmesh serve`, a private
Redis) with a fixture API key. No response may be a 5xx, none may break the documented schema.
Bounded (examples per operation, a time cap, a fixed seed) so that CI stays fast."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.ops.conftest import KEYS

ROOT = Path(__file__).resolve().parents[2]
#: every documented status, header and body; 405s that list their methods in Allow; no auth
#: that is ignored; a created job that can be read. Not use_after_free: DELETE of an unfinished
#: job cancels it, and the canceled job stays readable until a second DELETE (docs/service.md).
CHECKS = ("not_a_server_error", "response_schema_conformance", "content_type_conformance",
          "status_code_conformance", "response_headers_conformance", "unsupported_method",
          "allow_header_conformance", "ignored_auth", "ensure_resource_availability")
OPENAPI = ROOT / "openapi" / "openapi.json"


def test_schemathesis_finds_no_5xx_and_no_schema_violation(api, workdir):
    a = api(BCCMESH_MAX_ACTIVE_JOBS_PER_OWNER="1000")
    location = str(OPENAPI) if OPENAPI.is_file() else a.url + "/openapi.json"
    report = workdir / "schemathesis.json"
    cmd = [str(Path(sys.executable).with_name("schemathesis")), "run", location,
           "--url", a.url, "--header", f"Authorization: Bearer {KEYS['fuzz']}",
           "--checks", ",".join(CHECKS),
           "--max-examples", "10", "--max-time", "20", "--seed", "20261212",
           "--phases", "examples,coverage,fuzzing,stateful", "--workers", "1",
           "--request-timeout", "20", "--no-shrink", "--suppress-health-check", "all",
           "--report", "json", "--report-json-path", str(report)]
    run = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=120)
    print(run.stdout[-4000:])
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:]
    # it really talked to the server: every operation of the document was exercised
    if OPENAPI.is_file():
        methods = {"get", "put", "post", "delete", "patch", "head", "options"}
        n_ops = sum(len(set(ops) & methods)
                    for ops in json.loads(OPENAPI.read_text())["paths"].values())
        assert f"Tested: {n_ops}" in run.stdout, run.stdout[-3000:]
