"""Errors of the ROS side.

::

    BridgeError                          anything raised by bridge/
     +-- GridMapError (ValueError)       a grid_map_msgs/GridMap that cannot be read or written
     |    +-- TileError                  a tile or tile manifest that does not fit its map
     +-- PathError (ValueError)          a nav_msgs/Path or design line that cannot be converted
     +-- PoseError (ValueError)          a geometry_msgs/PoseStamped or pose that cannot be converted
     +-- FrameError (ValueError)         a message in another frame than the machine's, a bad frame
     +-- InputRefused (ValueError)       a machine's message refused before any work (.reason)
     +-- RelayRequestError (ValueError)  one client message the local relay cannot serve
     +-- JsonSpanError (ValueError)      a relay frame that is not one JSON object

RelayRequestError and JsonSpanError stay importable from where the relay uses them
(``embank.bridge.relay_state``, ``embank.bridge.jsonspan``).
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


class PoseError(BridgeError, ValueError):
    """A machine pose or a geometry_msgs/PoseStamped message is invalid."""


class FrameError(BridgeError, ValueError):
    """A message is in another frame than its link's, or a frame cannot be made."""


class InputRefused(BridgeError, ValueError):
    """A machine's map, tile manifest, tile or pose refused by bridge/checks.py; ``reason`` is
    one of its REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


class RelayRequestError(BridgeError, ValueError):
    """One client message cannot be served; becomes a status message to that client."""


class JsonSpanError(BridgeError, ValueError):
    """The text is not one JSON object."""
