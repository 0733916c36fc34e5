"""Synthetic ground-truth 360° videos: textured rooms, sun or lamp light, known camera paths.

``render_synthetic(out_dir, …)`` writes video.mp4, groundtruth.tum, points.ply, env/*.exr and
scene.json (see :mod:`engine.synth.render`); ``make_path`` builds the camera paths alone;
``render_frame_hdr`` renders one linear HDR equirect frame of a :class:`Scene` (tests use it with
``scene.with_markers([...])``). Rendering is a GLSL ray caster on a headless EGL context.
"""
from .paths import PATH_NAMES, make_path, make_path_info
from .render import SynthResult, area_downsample, render_synthetic
from .renderer import SynthRenderer, render_frame_hdr
from .scene import Box, Marker, Scene, make_scene
from .tone import ToneCurve
from .variation import Variation

__all__ = [
    "render_synthetic", "SynthResult", "make_path", "make_path_info", "PATH_NAMES",
    "render_frame_hdr", "SynthRenderer",
    "make_scene", "Scene", "Box", "Marker", "ToneCurve", "area_downsample", "Variation",
]
