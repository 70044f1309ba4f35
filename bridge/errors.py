"""Errors of the ROS side.

::

    BridgeError                      anything raised by bridge/
     +-- GridMapError (ValueError)   a grid_map_msgs/GridMap that cannot be read or written
     |    +-- TileError              a tile or tile manifest that does not fit its map
     +-- PathError (ValueError)      a nav_msgs/Path or design line that cannot be converted
"""

from __future__ import annotations


class BridgeError(Exception):
    """Base of every error raised by the bridge package."""


class GridMapError(BridgeError, ValueError):
    """A GridMap message or the maps to put into one are invalid; the message names the field."""


class TileError(GridMapError):
    """A tile or a tile manifest is inconsistent with the map it belongs to."""


class PathError(BridgeError, ValueError):
    """A design line or a nav_msgs/Path message is invalid."""
