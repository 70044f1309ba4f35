"""Errors of the wire models: one root, so a caller catches ``SchemaError`` alone.

Error tree::

    ValueError
     +-- SchemaError               a document that does not make the domain value it claims
          +-- MapDecodeError       the heights of a map document do not decode to its cells
          +-- NotStorableError     a NUL character or a non-finite number in a field
          +-- HopsInputError       a Hops solve request misses an input or mistypes one
          +-- AbsentKeyError       a key a typed document was not given (also a KeyError)

pydantic turns a ValueError raised inside a validator into a ValidationError naming the
field, so NotStorableError reaches callers of ``model_validate`` as a ValidationError.
MapDecodeError comes from ``MapPayload.to_domain`` after validation.
"""

from __future__ import annotations


class SchemaError(ValueError):
    """A wire document cannot become the domain value it claims to be."""


class MapDecodeError(SchemaError):
    """The heights of a map document do not decode to the frame's cells."""


class NotStorableError(SchemaError):
    """A NUL character or a non-finite number, which no text column or JSON can hold."""


class HopsInputError(SchemaError):
    """A Hops solve request that misses an input or holds a value of the wrong kind."""


class AbsentKeyError(SchemaError, KeyError):
    """A key a typed document (schemas.service's dict-like models) was not given."""
