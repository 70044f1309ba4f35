"""The `embank` command: one entry point for every tool of the robotic embankment system."""

__version__ = "0.1.0"
