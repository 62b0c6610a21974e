"""The API's OpenAPI schema, as the console's TypeScript types are generated from it:
`python -m imulab.server.openapi > frontend/openapi.json` (`make api-types` runs it and
openapi-typescript)."""

from __future__ import annotations

import json
import sys
from typing import Any

from imulab.server.app import create_app
from imulab.server.settings import ServerSettings


def schema() -> dict[str, Any]:
    """The schema of the app as `imulab serve` builds it (no rig, database or 3D view is
    opened to make it)."""
    return create_app(ServerSettings(viser_port=None)).openapi()


if __name__ == "__main__":
    sys.stdout.write(json.dumps(schema(), indent=1, sort_keys=True) + "\n")
