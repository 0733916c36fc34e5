"""The compositing renderer (moderngl, headless EGL): glTF objects lit by the shot's probes and key
lights, drawn around the camera into an equirect or perspective view, then put over the footage
through the same camera response. See docs/architecture.md ("Renderer")."""
from .brdf_lut import load_split_sum_lut, split_sum_lut
from .camera_response import composite_over, decode_footage, encode_like_footage
from .frame_scene import (DirectionalLight, FrameScene, Light, ObjectDraw, ObjectStyle, PointLight, Probe,
                          ProbeSet)
from .gpu_asset import AssetHandle
from .renderer import Renderer

__all__ = ["Renderer", "AssetHandle", "FrameScene", "ObjectDraw", "ObjectStyle", "Probe", "ProbeSet",
           "DirectionalLight", "PointLight", "Light", "encode_like_footage", "decode_footage", "composite_over",
           "split_sum_lut", "load_split_sum_lut"]
