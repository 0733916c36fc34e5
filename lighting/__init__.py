"""Lighting from the video: stabilisation, HDR recovery, probes, key light, ground plane (headless)."""
