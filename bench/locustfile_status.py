"""Locust users of `bench/service_load.py`: clients polling the service's two reads.

The target comes from the environment the driver sets: ``BCCMESH_BENCH_KEY`` (the API key),
``BCCMESH_BENCH_JOB`` (the job id a status read asks for) and ``BCCMESH_BENCH_READ`` (``status``
or ``list``: one kind of read per run, so that each run's figures are that read's alone).
"""
from __future__ import annotations

import os

from locust import FastHttpUser, constant, task

KEY = os.environ["BCCMESH_BENCH_KEY"]
JOB = os.environ["BCCMESH_BENCH_JOB"]
READ = os.environ["BCCMESH_BENCH_READ"]
LIST_LIMIT = int(os.environ.get("BCCMESH_BENCH_LIST_LIMIT", "100"))


class Poller(FastHttpUser):
    # no think time: each user sends its next request as soon as the last one is answered, so
    # the figures are the server's capacity at this many concurrent clients
    wait_time = constant(0)

    def on_start(self):
        self.headers = {"Authorization": f"Bearer {KEY}"}

    @task
    def read(self):
        if READ == "status":
            path, name = f"/v1/jobs/{JOB}", "GET /v1/jobs/{id}"
        else:
            path, name = f"/v1/jobs?limit={LIST_LIMIT}", f"GET /v1/jobs?limit={LIST_LIMIT}"
        with self.client.get(path, headers=self.headers, name=name,
                             catch_response=True) as resp:
            if resp.status_code != 200:
                resp.failure(f"HTTP {resp.status_code}")
