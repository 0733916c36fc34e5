"""Colour: the Rec. 709 luma weights, and the sRGB curve (IEC 61966-2-1) between linear light and
the 8-bit codes of footage and textures."""
import numpy as np

LUMA = np.array([0.2126, 0.7152, 0.0722])   # Rec. 709 / sRGB primaries: linear RGB → luminance Y


def srgb_oetf(y: np.ndarray) -> np.ndarray:
    """Linear light → sRGB-encoded value in [0, 1] (the camera curve panocomp assumes)."""
    y = np.asarray(y, np.float64)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(np.maximum(y, 0.0031308), 1 / 2.4) - 0.055)


def srgb_eotf(e: np.ndarray) -> np.ndarray:
    """sRGB-encoded value → linear light."""
    e = np.asarray(e, np.float64)
    return np.where(e <= 0.04045, e / 12.92, np.power((e + 0.055) / 1.055, 2.4))
