"""Errors of the terrain package: one root, so a caller catches ``TerrainError`` alone.

Error tree::

    ValueError
     +-- TerrainError                 anything the terrain package refuses
          +-- FrameError              a frame parameter or a map on it is invalid (terrain.frame)
          +-- GriddingError           points or gridding options that cannot be gridded
          +-- HoleFillError           a hole-filling parameter is invalid
          +-- HydrologyError          a flow or pond parameter is invalid (terrain.hydrology)
          +-- MetricError             maps or arrays a metric cannot compare
          +-- PlausibilityError       a parameter of a plausibility rule is invalid
          +-- SoilError               an unknown soil or a slope the soil model cannot take
          +-- SyntheticSurveyError    a parameter of a synthetic survey is invalid
          +-- TerrainIOError          a terrain file or its bytes (tree in terrain.io.errors)
               +-- UnsupportedFormatError, MissingFileError, CorruptFileError,
                   EmptyPointCloudError, LimitExceededError, MissingExtraError

Each class stays importable where it was first defined (``embank.terrain.frame.FrameError``,
``embank.terrain.gridding.GriddingError``, ...). All are ValueErrors: bad input, named in the
message with its value.
"""

from __future__ import annotations


class TerrainError(ValueError):
    """The terrain package refuses its input."""


class FrameError(TerrainError):
    """A frame parameter is invalid (bad resolution, size, or too many cells)."""


class GriddingError(TerrainError):
    """Bad gridding parameters or points (NaN/inf coordinates, wrong shape, no points)."""


class HoleFillError(TerrainError):
    """A hole-filling parameter is invalid."""


class MetricError(TerrainError):
    """Inputs of a metric do not fit together (frames, shapes, resolution, mask)."""


class SyntheticSurveyError(TerrainError):
    """A parameter of a synthetic survey is invalid."""


class HydrologyError(TerrainError):
    """A flow, pond or outlet parameter is invalid."""


class PlausibilityError(TerrainError):
    """A parameter of a survey plausibility rule is invalid (terrain.plausibility)."""


class SoilError(TerrainError):
    """An unknown soil type, or a slope or slip depth the infinite-slope model cannot take."""
