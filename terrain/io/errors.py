"""Errors of terrain.io: a file that cannot be read or written as the format it claims.

Error tree::

    TerrainError (embank.terrain.errors; a ValueError)
    └── TerrainIOError              any problem with a terrain file or its bytes
        ├── UnsupportedFormatError  the extension or format name is not one we know
        ├── MissingFileError        the path does not exist (also a FileNotFoundError)
        ├── CorruptFileError        empty, truncated, or not the format it claims
        ├── EmptyPointCloudError    a valid point file that holds zero points
        ├── LimitExceededError      the header claims more (cells, points, header bytes)
        │                           than the reader's limits allow; refused before any work
        └── MissingExtraError       an optional dependency is not installed (names the extra)

Every message is one sentence naming the file (or format) and what is wrong with it, so
the CLI prints it as is and the service maps it to a 4xx response.
"""

from __future__ import annotations

from embank.terrain.errors import TerrainError


class TerrainIOError(TerrainError):
    """A terrain file (points or raster) cannot be read or written."""


class UnsupportedFormatError(TerrainIOError):
    """The file extension or format name is not supported."""


class MissingFileError(TerrainIOError, FileNotFoundError):
    """The input file does not exist."""


class CorruptFileError(TerrainIOError):
    """The file is empty, truncated, or not of the format its name claims."""


class EmptyPointCloudError(TerrainIOError):
    """The point file is valid but holds no points."""


class LimitExceededError(TerrainIOError):
    """The file's header claims more cells, points or header bytes than the limits allow."""


class MissingExtraError(TerrainIOError):
    """An optional dependency is not installed; the message names the extra that brings it."""
