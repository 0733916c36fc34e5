"""Colour constants shared by every module that weighs RGB into one brightness."""
import numpy as np

LUMA = np.array([0.2126, 0.7152, 0.0722])   # Rec. 709 / sRGB primaries: linear RGB → luminance Y
