"""``python -m service.openapi_export`` prints the OpenAPI document of the app (``make openapi``
writes it to ``openapi/openapi.json``; a test fails when the checked-in file drifts)."""
from __future__ import annotations

import json
import sys


def spec() -> dict:
    from .app import create_app
    from jobs.settings import Settings
    # the document does not depend on the deployment: no Redis, no keys file needed
    return create_app(Settings(redis_url=None, api_keys_file=None,
                               storage_dir="/nonexistent-bccmesh-openapi")).openapi()


def render() -> str:
    return json.dumps(spec(), indent=2, sort_keys=True) + "\n"


def main() -> None:
    sys.stdout.write(render())


if __name__ == "__main__":
    main()
