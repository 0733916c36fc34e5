"""The lights of a shot (what ``lights.json`` holds when the user placed none): the key light(s)
seen in the video, a sun that shines in through a window when none is in view, and how bright
each one is (lighting.light_intensity)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from panocomp.engine.progress import Progress

from .key_light_video import estimate_key_light_video
from .light_intensity import measure_intensities, probe_maps
from .sun_patch import sun_through_window


def estimate_scene_lights(video, stabilising_rotations: np.ndarray, centres: np.ndarray, probes_dir: Path,
                          probes_doc: dict, floor_y: float | None, ceiling_y: float | None,
                          frame_size: tuple[int, int], max_lights: int,
                          progress: Progress | None = None) -> tuple[list, list[str]]:
    """The shot's lights in the levelled world, strongest first, and warnings for the user.

    ``stabilising_rotations``/``centres``: per video frame, levelled world; ``floor_y``/``ceiling_y``:
    heights of the floor and ceiling in that world (None: unknown); ``frame_size``: the video's
    (width, height), for each light's pixel in a stabilised frame."""
    warnings: list[str] = []
    lights = estimate_key_light_video(video, stabilising_rotations, centres, max_lights=max_lights,
                                      progress=progress)
    maps = probe_maps(probes_dir, probes_doc)
    if not any(lt.kind == "sun" for lt in lights):
        # indoors the sun is seen, if at all, only from inside its beam: find its patch
        sun = sun_through_window(maps, [pr["position"] for pr in probes_doc["probes"]], floor_y,
                                 float(probes_doc.get("nadir_mask_deg", 20.0)), frame_size, ceiling_y=ceiling_y)
        if sun is not None:
            lights = ([sun] + lights)[:max_lights]
            warnings.append("the sun is not in view: its direction comes from the sunlit patch on the "
                            "floor and the window it comes through"
                            + (" (the patch is in the camera's highlights: its intensity is a lower bound)"
                               if sun.saturated else ""))
    measure_intensities(lights, probes_dir, probes_doc, floor_y, maps)
    warnings += [f"the {lt.kind}: {note}" for lt in lights if (note := lt.direction_note())]
    if not lights:
        warnings.append("no dominant light visible in the video: place the light by hand")
    return lights, warnings


__all__ = ["estimate_scene_lights"]
