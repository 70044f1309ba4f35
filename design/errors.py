"""Errors of the design package.

Error tree::

    ValueError
     +-- DesignError            anything the design package refuses
          +-- SpecError         a field of the design spec is invalid (``.field`` names it)

A SpecError's message starts with the dotted field name, e.g.
``SpecError("crest.width_m must be > 0, got -1")``; ``.field`` is ``"crest.width_m"``.
"""

from __future__ import annotations


class DesignError(ValueError):
    """The design package refuses its input."""


class SpecError(DesignError):
    """A field of the design spec is invalid; ``field`` holds its dotted name."""

    def __init__(self, field: str, message: str | None = None) -> None:
        if message is None:
            # SpecError("crest.width_m must be > 0, got -1"): the field is the first word.
            message = field
            field = field.split(" ", 1)[0]
        else:
            message = f"{field} {message}"
        super().__init__(message)
        self.field = field
