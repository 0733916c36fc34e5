"""The camera response the objects go through, and compositing them over a frame.

The probes' HDR was recovered by inverting the footage's camera response for every unclipped pixel
(engine.camera_response; sRGB unless the project says otherwise), so the forward of that response
puts an object's linear radiance on the video's 8-bit scale: a white diffuse object lit by the
probe then encodes like a white wall of the video. Compositing happens in that same linear light:
``C = O_premultiplied + (1 − α) · B'`` (α = coverage), so anti-aliased edges mix as light does, where
B' is the background with the objects' shadows on the ground plane (differential rendering).
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.camera_response import SRGB, CameraResponse


def encode_like_footage(linear_rgb: np.ndarray, response: CameraResponse = SRGB) -> np.ndarray:
    """uint8 code values of linear radiance (map units), as the camera would have recorded them."""
    return response.encode_codes(linear_rgb)


def decode_footage(codes: np.ndarray, response: CameraResponse = SRGB) -> np.ndarray:
    """float32 linear radiance of uint8 code values (what the ITM took for unclipped pixels)."""
    return response.decode_codes(codes)


def composite_over(objects: np.ndarray, frame: np.ndarray, plane_change: np.ndarray | None = None,
                   response: CameraResponse = SRGB) -> np.ndarray:
    """The frame (H, W, 3) uint8 with premultiplied linear RGBA ``objects`` (H, W, 4) over it, and
    the change they make to the ground plane (``Renderer``'s ``plane_change``, H, W, 3) applied
    under them: differential rendering, C = α·O + (1 − α)·(B + L_with − L_without), where the
    plane's albedo B / E_without makes B + L_with − L_without = B · (1 + plane_change).

    Pixels no object covers and whose plane change is 0 come back exactly as given.
    """
    obj = np.asarray(objects, np.float32)
    frame = np.asarray(frame)
    if obj.shape[:2] != frame.shape[:2] or obj.shape[2] != 4:
        raise ValueError(f"objects {obj.shape} do not match the frame {frame.shape}")
    alpha = obj[..., 3:4]
    touched = alpha[..., 0] > 0.0
    if plane_change is not None:
        change = np.asarray(plane_change, np.float32)
        if change.shape != frame.shape[:2] + (3,):
            raise ValueError(f"plane change {change.shape} does not match the frame {frame.shape}")
        touched |= np.any(change != 0.0, axis=2)
    out = frame[..., :3].copy()
    if np.any(touched):
        background = decode_footage(frame[touched, :3], response)
        if plane_change is not None:
            background = background * np.maximum(1.0 + change[touched], 0.0)
        out[touched] = encode_like_footage(obj[touched, :3] + (1.0 - alpha[touched]) * background, response)
    return out


__all__ = ["encode_like_footage", "decode_footage", "composite_over"]
