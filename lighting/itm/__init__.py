"""Inverse tone mapping (HDR recovery) of 8-bit 360° frames; see api.py."""
from .api import AUTO_METHOD, METHODS, itm_file, load_ldr, recover_hdr, validate_ldr

__all__ = ["recover_hdr", "load_ldr", "itm_file", "validate_ldr", "AUTO_METHOD", "METHODS"]
