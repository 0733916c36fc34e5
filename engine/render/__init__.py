"""The compositing renderer (moderngl, headless EGL): glTF objects lit by the shot's probes and key
lights, shadowing the ground plane, drawn around the camera into an equirect or perspective view,
then put over the footage through the same camera response (differential rendering).
See docs/architecture.md ("Renderer")."""
from .brdf_lut import load_split_sum_lut, split_sum_lut
from .camera_response import composite_over, decode_footage, encode_like_footage
from .frame_scene import (DirectionalLight, FrameScene, Light, ObjectDraw, ObjectStyle, PointLight, Probe,
                          ProbeSet)
from .gpu_asset import AssetHandle
from .renderer import FrameLayers, PassCounters, Renderer

__all__ = ["Renderer", "FrameLayers", "PassCounters", "AssetHandle", "FrameScene", "ObjectDraw", "ObjectStyle",
           "Probe", "ProbeSet", "DirectionalLight", "PointLight", "Light", "encode_like_footage", "decode_footage",
           "composite_over", "split_sum_lut", "load_split_sum_lut"]
