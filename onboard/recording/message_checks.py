"""Every message of a recording that says it is ours is checked before the pipeline sees it.

A file with valid chunks and our metadata can still hold a message that is not what its channel
says (an ``/imu`` message with a string for ``accel``, a ``/truth`` PNG that is not one): the
JSON messages are validated against their channel's JSON Schema (:mod:`onboard.recording.schemas`, the
one embedded in the file), with ``fastjsonschema``; what a schema cannot say (a decodable image, a
PNG of the frame's size, a finite time) is checked where the message is decoded. A failure is
:class:`BadMessage`, which the reader turns into one line naming the file, the topic and the
message (its index in the file).
"""
from __future__ import annotations

import json
import math
from typing import Any

import fastjsonschema

from onboard.recording.schemas import PROJECT_SCHEMAS

__all__ = ["BadMessage", "checked_json", "finite_time"]

#: each schema compiled to a Python function once (``fastjsonschema``; ``jsonschema``'s validators
#: are too slow for every IMU message of a drive, docs/recording.md)
_VALIDATORS = {name: fastjsonschema.compile({**schema, "$schema": "http://json-schema.org/draft-07/schema#"})
               for name, schema in PROJECT_SCHEMAS.items()}


class BadMessage(ValueError):
    """A message that does not match its channel (the text says what is wrong)."""


def checked_json(data: bytes, schema_name: str) -> dict[str, Any]:
    """``data`` parsed as JSON and validated against the project schema ``schema_name``."""
    try:
        payload = json.loads(data)
    except (ValueError, RecursionError) as exc:
        raise BadMessage(f"not JSON ({exc})") from None
    validator = _VALIDATORS.get(schema_name)
    if validator is None:
        raise BadMessage(f"schema {schema_name!r} is not one of this program's")
    try:
        validator(payload)
    except fastjsonschema.JsonSchemaValueException as exc:
        raise BadMessage(f"{exc.message[:160]} (schema {schema_name})") from None
    return payload


def finite_time(payload: dict[str, Any], key: str = "t_host") -> dict[str, Any]:
    """``payload`` whose ``key`` is a finite number of seconds (JSON allows NaN and Infinity)."""
    t = payload.get(key)
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise BadMessage(f"{key} = {t!r} is not a finite time")
    return payload
