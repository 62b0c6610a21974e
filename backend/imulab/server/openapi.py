"""The API's OpenAPI schema, as the console's TypeScript types are generated from it:
`python -m imulab.server.openapi > frontend/openapi.json` (`make api-types` runs it and
openapi-typescript). The websockets' messages (server/messages.py) are no HTTP answers, so
they are added as extra component schemas."""

from __future__ import annotations

import json
import sys
from typing import Any

from pydantic.json_schema import models_json_schema

from imulab.server.app import create_app
from imulab.server.messages import MESSAGES
from imulab.server.settings import ServerSettings

REF_TEMPLATE = "#/components/schemas/{model}"


def message_schemas() -> dict[str, Any]:
    """The websocket messages' schemas (as they are sent) and those they refer to, by name."""
    _, top = models_json_schema([(m, "serialization") for m in MESSAGES], ref_template=REF_TEMPLATE)
    return top["$defs"]


def schema() -> dict[str, Any]:
    """The schema of the app as `imulab serve` builds it (no rig, database or 3D view is
    opened to make it), with the websockets' messages among its components."""
    spec = create_app(ServerSettings(viser_port=None)).openapi()
    components = spec.setdefault("components", {}).setdefault("schemas", {})
    for name, message in message_schemas().items():
        if components.get(name, message) != message:
            raise RuntimeError(f"a websocket message's schema {name!r} clashes with an answer's")
        components[name] = message
    return spec


if __name__ == "__main__":
    sys.stdout.write(json.dumps(schema(), indent=1, sort_keys=True) + "\n")
