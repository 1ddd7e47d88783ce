"""An offline 3D replay viewer in one HTML file (``psp view``, ``psp playtest --viewer``)."""

from reports.viewer.page import render_viewer, write_viewer
from reports.viewer.payload import ViewerPlay, build_payload

__all__ = ["ViewerPlay", "build_payload", "render_viewer", "write_viewer"]
