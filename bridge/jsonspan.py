"""Parse a JSON object once and keep the raw text of chosen fields.

The relay forwards a published ``msg`` to every subscriber. Re-encoding a map of a million
floats costs more than parsing it; keeping the raw span lets the relay build the outgoing
frame by string concatenation, byte for byte what the publisher sent (NaN literals too).
"""

from __future__ import annotations

import json
from typing import Any

from embank.bridge.errors import JsonSpanError

_DECODER = json.JSONDecoder()
_WHITESPACE = " \t\n\r"


def _skip(text: str, idx: int) -> int:
    """The index of the first character at or after idx that is not JSON whitespace."""
    while idx < len(text) and text[idx] in _WHITESPACE:
        idx += 1
    return idx


def _expect(text: str, idx: int, char: str) -> int:
    if text[idx : idx + 1] != char:
        raise JsonSpanError(f"expected {char!r} at character {idx}")
    return _skip(text, idx + 1)


def parse_object_keeping(text: str, keep: frozenset[str]) -> tuple[dict[str, Any], dict[str, str]]:
    """(fields, raw) of a JSON object: every field parsed, and the raw text of those in keep."""
    fields: dict[str, Any] = {}
    raw: dict[str, str] = {}
    try:
        idx = _expect(text, _skip(text, 0), "{")
        if text[idx : idx + 1] == "}":
            idx += 1
        else:
            while True:
                if text[idx : idx + 1] != '"':
                    raise JsonSpanError(f"expected a key at character {idx}")
                key, idx = _DECODER.raw_decode(text, idx)  # a JSON string: the key
                idx = _expect(text, _skip(text, idx), ":")
                value, end = _DECODER.raw_decode(text, idx)
                fields[key] = value
                if key in keep:
                    raw[key] = text[idx:end]
                idx = _skip(text, end)
                if text[idx : idx + 1] == ",":
                    idx = _skip(text, idx + 1)
                    continue
                idx = _expect(text, idx, "}") if text[idx : idx + 1] == "}" else -1
                if idx < 0:
                    raise JsonSpanError("expected ',' or '}' after a value")
                break
    except json.JSONDecodeError as exc:
        raise JsonSpanError(str(exc)) from exc
    if _skip(text, idx) != len(text):
        raise JsonSpanError(f"extra text after the object at character {idx}")
    return fields, raw
