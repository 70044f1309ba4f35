"""Errors of the design package.

Error tree::

    ValueError
     +-- DesignError            anything the design package refuses
          +-- SpecError         a field of the design spec is invalid (``.field`` names it)
          +-- GeometryError     a design line or station that does not fit the map or the line
          +-- ExportError       an export format we do not write, or a file we cannot read back
          +-- GeoreferenceError a local origin beyond the coordinate limit or its CRS's area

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


class GeometryError(DesignError):
    """A design line does not cross the map, or a station lies off the line."""


class ExportError(DesignError):
    """An export format that is not one of ours, or an export file that cannot be read back."""


class GeoreferenceError(DesignError):
    """A local origin beyond the coordinate limit or outside its CRS's area of use."""
