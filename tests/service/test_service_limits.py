"""Limits, validation and idempotency against a real uvicorn + Redis. The ``idle`` API has its own
queue with no worker, so its jobs stay queued and the active-jobs limit is deterministic."""
from __future__ import annotations

import io
import json
import select
import socket

import numpy as np
import pytest

from tests.service.common import KEYS, SMALL, SPHERE

PROBLEM = "application/problem+json"


def _problem(resp, status):
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"].startswith(PROBLEM)
    body = resp.json()
    assert body["status"] == status and body["detail"] and body["type"] and body["title"]
    assert "Traceback" not in resp.text and "/storage/" not in resp.text
    return body


def test_bad_option_is_422_naming_the_field(idle):
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": {"h_max": -1}}), 422)
        assert body["field"] == "options.h_max" and "options.h_max" in body["detail"]
        body = _problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": {"h_mxa": 1}}), 422)
        assert body["field"] == "options.h_mxa"
        bad = {"box": SPHERE["box"], "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": -1}}}
        body = _problem(c.post("/v1/jobs", json={"csg": bad}), 422)
        assert body["field"] == "csg.shape.sphere.radius"


def test_malformed_json_is_422(idle):
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", content=b'{"csg": {"box": ',
                               headers={"content-type": "application/json"}), 422)
        assert body["field"] == "body" and "not valid JSON" in body["detail"]
        body = _problem(c.post("/v1/jobs", files={"volume": ("v.npy", b"x" * 10),
                                                  "options": (None, "{not json")}), 422)
        assert body["field"] == "options"
        # a query parameter of the wrong type: FastAPI's validation, as a problem too
        body = _problem(c.get("/v1/jobs", params={"limit": "many"}), 422)
        assert body["field"] == "limit"


def test_not_a_volume_is_422(idle):
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", files={"volume": ("scan.tif", b"this is no TIFF" * 100)}),
                        422)
        assert body["field"] == "volume" and "scan.tif" in body["detail"]
        body = _problem(c.post("/v1/jobs", files={"volume": ("scan.docx", b"PK")}), 422)
        assert body["field"] == "volume"


def test_header_over_max_voxels_is_413(idle):
    # a valid .npy header promising 200^3 voxels (MAX_VOXELS is 100^3 here) and no data
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "|u1", "fortran_order": False, "shape": (200, 200, 200)})
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", files={"volume": ("big.npy", buf.getvalue())}), 413)
        assert body["limit"] == "MAX_VOXELS" and body["value"] == 100 ** 3
        assert "MAX_VOXELS" in body["detail"] and str(100 ** 3) in body["detail"]


def test_estimated_tets_over_max_tets_is_413(idle):
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": {"h_max": 0.01,
                                                                            "h_min": 0.001}}), 413)
        assert body["limit"] == "MAX_TETS" and body["value"] == 1_000_000


def test_content_length_over_max_upload_is_413(idle):
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", files={"volume": ("a.npy", b"\0" * (1 << 20))}), 413)
        assert body["limit"] == "MAX_UPLOAD_BYTES" and body["value"] == 1 << 20


@pytest.mark.parametrize("kind", ["multipart", "json"])
def test_declared_length_over_cap_is_413_before_the_body_is_sent(idle, kind):
    """A Content-Length of 64 MiB against a 1 MiB cap, with only the first 64 KiB of the body
    sent: the 413 comes while the rest of the body was never sent (a server that read the body
    whole would wait for it until the socket timeout, and the test would fail)."""
    host, port = "127.0.0.1", idle.api.port
    boundary = "bccmeshtestboundary"
    ctype = ("application/json" if kind == "json"
             else f"multipart/form-data; boundary={boundary}")
    head = (b'{"csg": ' if kind == "json" else
            (f"--{boundary}\r\nContent-Disposition: form-data; name=\"volume\"; "
             f"filename=\"big.raw\"\r\nContent-Type: application/octet-stream\r\n\r\n").encode())
    with socket.create_connection((host, port)) as s:
        s.settimeout(20)
        s.sendall((f"POST /v1/jobs HTTP/1.1\r\nHost: {host}\r\n"
                   f"Authorization: Bearer {KEYS['carol']}\r\nContent-Type: {ctype}\r\n"
                   f"Content-Length: {64 << 20}\r\n\r\n").encode() + head + b" " * (64 << 10))
        reply = b""
        try:
            while b"\r\n\r\n" not in reply:
                more = s.recv(65536)
                if not more:
                    break
                reply += more
        except ConnectionResetError:
            pass
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]
    assert b"application/problem+json" in reply
    assert [p for p in (idle.storage / "jobs").rglob("*") if p.name.endswith(".tmp")] == []


def test_chunked_upload_over_cap_is_refused_before_the_end(idle):
    """A chunked body (no Content-Length) of 64 MiB from a generator against a 1 MiB cap: the
    server answers 413 while the client is still sending, so it never read the body whole, and
    leaves no partial file behind."""
    host, port = "127.0.0.1", idle.api.port
    boundary = "bccmeshtestboundary"
    total = 64 << 20
    pulled = {"bytes": 0}

    def body():
        head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"volume\"; "
                f"filename=\"big.raw\"\r\nContent-Type: application/octet-stream\r\n\r\n").encode()
        yield head
        chunk = b"\0" * (64 << 10)
        while pulled["bytes"] < total:
            yield chunk

    s = socket.create_connection((host, port))
    s.sendall((f"POST /v1/jobs HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {KEYS['carol']}\r\n"
               f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
               "Transfer-Encoding: chunked\r\n\r\n").encode())
    reply = b""
    try:
        for piece in body():
            r, _, _ = select.select([s], [], [], 0.002)
            if r:  # the server answered: stop sending, as a real client would
                reply = s.recv(65536)
                break
            s.sendall(b"%x\r\n%s\r\n" % (len(piece), piece))
            pulled["bytes"] += len(piece)
        else:
            s.sendall(b"0\r\n\r\n")
        s.settimeout(10)
        while b"\r\n\r\n" not in reply:
            more = s.recv(65536)
            if not more:
                break
            reply += more
    except (BrokenPipeError, ConnectionResetError):
        pass
    finally:
        s.close()
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]
    assert b"application/problem+json" in reply
    sent = pulled["bytes"]
    assert sent < total // 4, f"the client could send {sent} of {total} bytes"
    leftovers = [p for p in (idle.storage / "jobs").rglob("*") if "big.raw" in p.name
                 or p.name.endswith(".tmp")]
    assert leftovers == []


def test_too_many_active_jobs_is_429_with_retry_after(idle):
    with idle.client("dave") as c:
        ids = []
        for i in range(2):
            r = c.post("/v1/jobs", json={"csg": SPHERE, "options": {**SMALL, "grading": 1 + i}})
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        body = _problem(c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL}), 429)
        assert int(c.post("/v1/jobs", json={"csg": SPHERE}).headers["Retry-After"]) > 0
        assert body["limit"] == "MAX_ACTIVE_JOBS_PER_OWNER" and body["value"] == 2
        # canceling one frees a slot
        assert c.delete(f"/v1/jobs/{ids[0]}").json()["status"] == "canceled"
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL})
        assert r.status_code == 202
        for j in (ids[1], r.json()["id"]):
            c.delete(f"/v1/jobs/{j}")


def test_idempotency_key(idle):
    with idle.client("carol") as c:
        body = {"csg": SPHERE, "options": SMALL}
        h = {"Idempotency-Key": "ci-run-17"}
        a = c.post("/v1/jobs", json=body, headers=h)
        b = c.post("/v1/jobs", json=body, headers=h)
        assert a.status_code == 202 and b.status_code == 202
        assert a.json()["id"] == b.json()["id"] and a.headers["Location"] == b.headers["Location"]
        other = _problem(c.post("/v1/jobs", json={**body, "options": {"h_max": 0.3}}, headers=h), 422)
        assert other["field"] == "Idempotency-Key"
        # the key belongs to its owner: bob's same key is another job
        with idle.client("bob") as cb:
            r = cb.post("/v1/jobs", json=body, headers=h)
            assert r.status_code == 202 and r.json()["id"] != a.json()["id"]
            cb.delete(f"/v1/jobs/{r.json()['id']}")
        listed = [j["id"] for j in c.get("/v1/jobs").json()["items"]]
        assert listed.count(a.json()["id"]) == 1
        assert c.delete(f"/v1/jobs/{a.json()['id']}").json()["status"] == "canceled"
        # the canceled job still answers for its key; once removed, the key makes a new job
        assert c.post("/v1/jobs", json=body, headers=h).json()["id"] == a.json()["id"]
        assert c.delete(f"/v1/jobs/{a.json()['id']}").status_code == 204
        again = c.post("/v1/jobs", json=body, headers=h)
        assert again.status_code == 202 and again.json()["id"] != a.json()["id"]
        c.delete(f"/v1/jobs/{again.json()['id']}")


def test_every_error_is_a_problem(idle):
    with idle.client("carol") as c:
        _problem(c.get("/v1/jobs/" + "0" * 32), 404)
        _problem(c.get("/v1/jobs/../../etc/passwd"), 404)
        _problem(c.get("/nowhere"), 404)
        _problem(c.put("/v1/jobs"), 405)
        _problem(c.post("/v1/jobs", content=b"x", headers={"content-type": "text/plain"}), 415)
    with idle.client(None) as anon:
        body = _problem(anon.get("/v1/jobs"), 401)
        assert anon.get("/v1/jobs").headers["WWW-Authenticate"].startswith("Bearer")
    with idle.client(None, headers={"Authorization": "Bearer wrong"}) as wrong:
        _problem(wrong.post("/v1/jobs", json={"csg": SPHERE}), 401)


@pytest.mark.parametrize("body", [
    b'{"csg": {"box": {"min": [0,0,0], "max": [1,1,1]}, "shape": {"sphere": {"center": [0,0,0], "radius": 1}}}, "options": {"h_max": NaN}}',
    b'{"csg": {"box": {"min": [0,0,0], "max": [1,1,1]}, "shape": {"sphere": {"center": [0,0,0], "radius": 1}}}, "options": {"h_max": 1e-300}}',
    b'{"csg": {"box": {"min": [0,0,0], "max": [0,1,1]}, "shape": {"sphere": {"center": [0,0,0], "radius": 1}}}}',
    b'{"csg": ' + b'[' * 100000 + b']' * 100000 + b'}',
    b'{"csg": 5}', b'[]', b'{"options": {}}', b'{"csg": {}, "extra": 1}',
])
def test_odd_submissions_are_4xx_problems(idle, body):
    with idle.client("carol") as c:
        r = c.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
        assert r.status_code in (413, 422), r.text
        _problem(r, r.status_code)


def _job_dirs(stack) -> set[str]:
    jobs = stack.storage / "jobs"
    return {p.name for p in jobs.iterdir()} if jobs.is_dir() else set()


def _npy(shape=(8, 8, 8)) -> bytes:
    """A boolean mask (it needs no inside rule)."""
    buf = io.BytesIO()
    np.save(buf, np.zeros(shape, bool))
    return buf.getvalue()


def test_number_that_overflows_to_infinity_is_422_and_leaves_no_job(idle):
    """1e999 is valid JSON but no finite double: refused at submit, in a JSON body and in an
    upload's options part, and neither leaves a record or a folder behind."""
    sphere = json.dumps(SPHERE).encode()
    with idle.client("carol") as c:
        total, dirs = c.get("/v1/jobs").json()["total"], _job_dirs(idle)
        r = c.post("/v1/jobs", content=b'{"csg": ' + sphere + b', "options": {"h_max": 1e999}}',
                   headers={"content-type": "application/json"})
        body = _problem(r, 422)
        assert body["field"] == "body" and "1e999" in body["detail"]
        r = c.post("/v1/jobs", files={"volume": ("v.npy", _npy()),
                                      "options": (None, '{"h_max": -1e400}')})
        body = _problem(r, 422)
        assert body["field"] == "options" and "1e400" in body["detail"]
        assert c.get("/v1/jobs").json()["total"] == total
    assert _job_dirs(idle) == dirs


@pytest.mark.parametrize("mib", [2, 60])
def test_options_limit_holds_for_json_submissions(roomy, mib):
    """MAX_OPTIONS_BYTES (1 MiB) bounds a JSON submission's options as it bounds an upload's
    options part: an `array` option of 2 or 60 MiB (under the 64 MiB body cap) is a 413 naming
    the limit, not a record of that size."""
    with roomy.client("carol") as c:
        total = c.get("/v1/jobs").json()["total"]
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": {**SMALL, "array": "a" * (mib << 20)}})
        body = _problem(r, 413)
        assert body["limit"] == "MAX_OPTIONS_BYTES" and body["value"] == 1 << 20
        assert c.get("/v1/jobs").json()["total"] == total


def test_multipart_body_without_its_closing_boundary_is_refused(idle):
    """A complete volume part, then an options part cut off (no closing boundary): never a job
    meshed with the default options."""
    b = "cutoffboundary"
    body = (f"--{b}\r\nContent-Disposition: form-data; name=\"volume\"; filename=\"v.npy\"\r\n"
            f"Content-Type: application/octet-stream\r\n\r\n").encode() + _npy() + (
            f"\r\n--{b}\r\nContent-Disposition: form-data; name=\"options\"\r\n\r\n"
            '{"h_max": 2, "thres').encode()
    with idle.client("carol") as c:
        total, dirs = c.get("/v1/jobs").json()["total"], _job_dirs(idle)
        r = c.post("/v1/jobs", content=body,
                   headers={"content-type": f"multipart/form-data; boundary={b}"})
        problem = _problem(r, 422)
        assert problem["field"] == "multipart" and "closing boundary" in problem["detail"]
        assert c.get("/v1/jobs").json()["total"] == total
    assert _job_dirs(idle) == dirs


def test_idempotency_key_matches_a_retried_upload(idle):
    """A retried upload has another multipart boundary (httpx draws one per request): the key
    matches on the parts' content, so the retry is the same job; other content is a 422."""
    vol = _npy((8, 8, 9))
    h = {"Idempotency-Key": "upload-retry-1"}
    with idle.client("carol") as c:
        a = c.post("/v1/jobs", files={"volume": ("v.npy", vol), "options": (None, '{"h_max": 2}')},
                   headers=h)
        b = c.post("/v1/jobs", files={"volume": ("v.npy", vol), "options": (None, '{"h_max": 2}')},
                   headers=h)
        assert a.status_code == 202 and b.status_code == 202, (a.text, b.text)
        assert a.json()["id"] == b.json()["id"]
        other = c.post("/v1/jobs", files={"volume": ("v.npy", vol),
                                          "options": (None, '{"h_max": 3}')}, headers=h)
        assert _problem(other, 422)["field"] == "Idempotency-Key"
        assert c.delete(f"/v1/jobs/{a.json()['id']}").json()["status"] == "canceled"
        assert c.delete(f"/v1/jobs/{a.json()['id']}").status_code == 204


def test_405_names_every_allowed_method(idle):
    """GET and POST /v1/jobs are two routes; the Allow header of a 405 names both."""
    with idle.client("carol") as c:
        r = c.put("/v1/jobs")
        _problem(r, 405)
        assert {m.strip() for m in r.headers["Allow"].split(",")} >= {"GET", "POST"}
        r = c.post("/v1/jobs/" + "0" * 32)
        _problem(r, 405)
        assert {m.strip() for m in r.headers["Allow"].split(",")} >= {"GET", "DELETE"}


def test_nesting_error_names_a_bounded_field(idle):
    shape = {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}
    for _ in range(150):
        shape = {"complement": {"union": [shape]}}
    with idle.client("carol") as c:
        body = _problem(c.post("/v1/jobs", json={"csg": {"box": SPHERE["box"], "shape": shape}}),
                        422)
    assert "deeper than" in body["detail"]
    assert body["field"].startswith("csg.shape.complement") and len(body["field"]) <= 200
    assert len(body["detail"]) <= 300


def test_raw_shape_whose_product_overflows_is_413_saying_so(idle):
    """2^21 * 2^21 * 2^22 = 2^64 voxels: zero in 64-bit arithmetic, so the exact count is what
    must be compared with MAX_VOXELS."""
    shape = [2 ** 21, 2 ** 21, 2 ** 22]
    with idle.client("carol") as c:
        r = c.post("/v1/jobs", files={"volume": ("v.raw", b"\0" * 64),
                                      "options": (None, json.dumps({"shape": shape, "dtype": "uint8"}))})
    body = _problem(r, 413)
    assert body["limit"] == "MAX_VOXELS" and str(2 ** 64) in body["detail"]
