"""What the panels show of a project's stage results (the light entry): its world and units, its
key lights, ground plane and probes. Read once per document / results change, never per repaint;
a missing or broken entry reads as "not processed yet", never as an error dialog."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from panocomp.engine.errors import PanocompError
from panocomp.app.pipeline.light_stage import light_result, read_entry_json

if TYPE_CHECKING:
    from panocomp.app.pipeline.scene_edit import SceneWorld


@dataclass
class SceneInfo:
    world: SceneWorld | None = None
    units: str = "scene units"            # how user numbers are read (scene_edit.units_text)
    lights: list[dict] = field(default_factory=list)
    lights_source: str = "none"           # "user" | "estimated" | "none" | "user (not processed yet)"
    probes: int | None = None             # None: not built yet
    ground_y: float | None = None         # the floor's y in the levelled world (scene units)

    @property
    def metres_per_unit(self) -> float | None:
        return None if self.world is None else self.world.metres_per_unit

    @property
    def metric(self) -> bool:
        return self.metres_per_unit is not None

    @property
    def unit_suffix(self) -> str:
        return " m" if self.metric else " u"

    def to_user(self, v):
        """Scene units → what the user reads (metres when the scale is known)."""
        return np.asarray(v, np.float64) * (self.metres_per_unit or 1.0)

    def to_scene(self, v):
        return np.asarray(v, np.float64) / (self.metres_per_unit or 1.0)


_LOOK_UP = object()


def scene_info(project, entry=_LOOK_UP) -> SceneInfo:
    """``entry``: the project's light entry when the caller has looked it up (None: there is none)."""
    if project is None:
        return SceneInfo()
    if entry is _LOOK_UP:
        try:
            entry = light_result(project)
        except (PanocompError, OSError, ValueError):
            entry = None
    from panocomp.app.pipeline.scene_edit import units_text, world_of   # (not at start-up)

    try:
        world = None if entry is None else world_of(entry)
    except (PanocompError, OSError, ValueError):
        world = None
    info = SceneInfo(world=world, units=units_text(world), ground_y=None if world is None else world.floor_y)
    if entry is not None:
        try:
            doc = read_entry_json(entry / "lights.json")
            info.lights = [lt for lt in doc.get("lights", []) if isinstance(lt, dict)]
            info.lights_source = str(doc.get("source", "estimated"))
        except (PanocompError, AttributeError):
            pass
        try:
            info.probes = len(read_entry_json(entry / "probes" / "probes.json").get("probes", []))
        except (PanocompError, AttributeError):
            info.probes = None
    elif project.settings.lights:
        info.lights = [dict(d) for d in project.settings.lights]
        info.lights_source = "user (not processed yet)"
    return info


def info_of(bundle, doc) -> SceneInfo:
    """The SceneInfo of a ShotLoader's bundle when it is of ``doc``'s project (else an empty one)."""
    if bundle is None or doc is None or bundle.project is not doc.project:
        return SceneInfo()
    return bundle.info


def light_label(light: dict) -> str:
    """"Sun · az 120°, el 35°" from a lights.json entry (or a user light)."""
    kind = str(light.get("kind", "light")).capitalize()
    d = np.asarray(light.get("direction", [0.0, 1.0, 0.0]), np.float64)
    n = float(np.linalg.norm(d)) or 1.0
    d = d / n
    az = float(np.degrees(np.arctan2(d[0], -d[2])))
    el = float(np.degrees(np.arcsin(np.clip(d[1], -1.0, 1.0))))
    return f"{kind} · az {az:.0f}°, el {el:.0f}°"


__all__ = ["SceneInfo", "scene_info", "info_of", "light_label"]
