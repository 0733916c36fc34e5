"""File formats shared by every stage: OpenEXR/Radiance HDR images, LDR images, PLY point clouds, NPZ."""
from .json_doc import json_safe, write_json
from .hdr_image import read_hdr_image, write_exr
from .image import read_image, read_mask, write_png
from .ply import read_ply, write_ply
from .npz import load_npz, save_npz

__all__ = ["json_safe", "write_json", "read_hdr_image", "write_exr", "read_image", "read_mask", "write_png", "read_ply", "write_ply", "load_npz", "save_npz"]
