"""imulab's versioned JSON documents (calibrations, trained models): the format and version
fields are checked before the contents, so a foreign or older file is named as such."""

from __future__ import annotations

import json
from typing import Any

from pydantic import ValidationError


def parse_versioned(
    text: str,
    source: str,
    *,
    format_name: str,
    version: int,
    noun: str,
    error: type[Exception],
    when_old: str = "",
) -> dict[str, Any]:
    """The document as a dict, or `error` naming `source` and what is wrong with it."""
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{source} is not JSON: {exc}") from exc
    if not isinstance(raw, dict) or raw.get("format") != format_name:
        raise error(f"{source} is not an imulab {noun} (format field)")
    if raw.get("version") != version:
        raise error(
            f"{source} is a version {raw.get('version')!r} {noun}; this imulab reads "
            f"version {version}{when_old}"
        )
    return raw


def first_problem(exc: ValidationError) -> str:
    """A validation error's first problem in words: where in the document, and what."""
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "the file"
    return f"{where}: {first['msg']}"
