"""Headless core of panocomp: geometry, video I/O, project files, synthetic scenes, rendering.

Never imports Qt or ``app``; ``sfm`` and ``lighting`` build on it.
"""
