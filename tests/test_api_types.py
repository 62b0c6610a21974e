"""The console's TypeScript types are generated from the server's OpenAPI schema
(frontend/src/api-types.ts, `make api-types`): the committed file must be what the schema
gives now, so a changed route cannot leave the console's shapes behind."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from imulab.server.openapi import schema

from .conftest import REPO

FRONTEND = REPO / "frontend"


def test_the_committed_typescript_types_match_the_api(tmp_path: Path) -> None:
    spec = tmp_path / "openapi.json"
    spec.write_text(json.dumps(schema(), indent=1, sort_keys=True) + "\n")
    generated = tmp_path / "api-types.ts"
    tool = FRONTEND / "node_modules" / ".bin" / "openapi-typescript"
    assert tool.is_file(), "frontend dependencies not installed: `make frontend`"
    subprocess.run(
        [str(tool), str(spec), "-o", str(generated)], check=True, capture_output=True, timeout=120
    )
    committed = (FRONTEND / "src" / "api-types.ts").read_text()
    assert generated.read_text() == committed, "the API changed: run `make api-types`"


def test_every_route_declares_what_it_answers() -> None:
    """No operation answers an untyped object: each has a response model, or is a
    download (a CSV, a JSON file, a C header) declared as such."""
    untyped = []
    for path, operations in schema()["paths"].items():
        for method, op in operations.items():
            ok = op.get("responses", {}).get("200") or op.get("responses", {}).get("201")
            content = (ok or {}).get("content", {})
            body = content.get("application/json", {}).get("schema", {})
            if content and body == {}:
                untyped.append(f"{method.upper()} {path}")
    assert not untyped, f"routes without a response model: {untyped}"
