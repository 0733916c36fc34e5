"""Video I/O for 360° equirectangular footage: probing, frame-exact reading, atomic 360° writing.

``probe_video`` / ``VideoReader`` give one :class:`~engine.errors.InputError` for any unusable file;
``VideoWriter`` writes H.264 with Spherical Video V1 + V2 metadata so players treat it as 360°.
"""
from .probe import ProjectionGuess, VideoInfo, check_projection, format_info, probe_video
from .reader import VideoReader
from .spherical_metadata import inject_spherical_metadata, read_spherical_metadata
from .writer import AudioSource, VideoWriter

__all__ = [
    "VideoInfo", "ProjectionGuess", "check_projection", "probe_video", "format_info",
    "VideoReader", "VideoWriter", "AudioSource", "inject_spherical_metadata", "read_spherical_metadata",
]
