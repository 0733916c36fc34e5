"""The key lights and ground plane of a project as a user edits them (the editor's lighting panel),
Qt-free. The light stage writes the lights it estimated into its entry's ``lights.json``; a user's
lights (``settings.lights``) replace them there on the next run. Editing one light therefore
first copies the estimated ones into ``settings.lights`` (so none is lost), then changes that
copy; ``settings.lights = None`` goes back to estimating. Directions are in the levelled world
(y up, −z forward), as azimuth (0 forward, +90 right) and elevation in degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from panocomp.engine.errors import InputError

from .edits import ChangeSettings, change_settings
from .light_stage import light_result, read_entry_json
from .stage_inputs import LIGHT_STAGE, project_cache

NEW_LIGHT_ELEVATION_DEG = 45.0
NEW_LAMP_DISTANCE_M = 2.0        # a sun turned into a lamp stands this far from the camera path
MIN_GROUND_POINTS = 3            # a plane needs three points


@dataclass
class LightingState:
    """What the panel shows: the light entry (the current one, else the last one built), whether it
    matches the project's settings, the lights (a user's, else the entry's), its ground plane."""

    entry: Path | None
    current: bool
    lights: list[dict]
    user: bool                                   # the lights are settings.lights
    ground: dict = field(default_factory=dict)   # ground.json ({} before processing)
    reference: np.ndarray = field(default_factory=lambda: np.zeros(3))   # mean camera centre
    metres_per_unit: float | None = None

    @property
    def processed(self) -> bool:
        return self.entry is not None


def lighting_state(project) -> LightingState:
    """The project's lights and ground as they stand; files that cannot be read count as absent."""
    from panocomp.engine.geometry import read_tum

    try:
        current = light_result(project)
    except InputError:       # the video is missing: the last entry built is still worth showing
        current = None
    entry = current
    if entry is None:
        latest = project_cache(project).latest(LIGHT_STAGE)
        entry = None if latest is None else latest[1]
    ground, shot_lights, reference = {}, [], np.zeros(3)
    if entry is not None:
        for name in ("ground.json", "lights.json"):
            try:
                doc = read_entry_json(entry / name)
            except InputError:
                continue
            if name == "ground.json":
                ground = doc
            else:
                shot_lights = [d for d in doc.get("lights", []) if isinstance(d, dict)]
        try:
            reference = read_tum(entry / "trajectory_levelled.tum").centres.mean(axis=0)
        except Exception:   # no path yet (or a damaged file): lamps measured from the origin
            reference = np.zeros(3)
    user = project.settings.lights is not None
    lights = [dict(d) for d in project.settings.lights] if user else [editable(d) for d in shot_lights]
    mpu = ground.get("metres_per_unit")
    return LightingState(entry, current is not None, lights, user, ground, np.asarray(reference, np.float64),
                         float(mpu) if mpu else None)


def editable(entry: dict) -> dict:
    """A lights.json entry as a user light: what the stage derives on reading (pixel, elevation …)
    left out, so project.json holds only what a user may set."""
    from panocomp.lighting.light import LightEntry

    return {k: v for k, v in entry.items() if k not in LightEntry.RECOMPUTED}


# --------------------------------------------------------------------------------------------
# angles, colour


def direction_from_angles(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """The unit vector towards azimuth / elevation (lighting.light.Light's angles)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(az) * math.cos(el), math.sin(el), -math.cos(az) * math.cos(el)])


def angles_of(direction: Sequence[float]) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of a direction (any length)."""
    d = np.asarray(direction, np.float64)
    d = d / max(float(np.linalg.norm(d)), 1e-300)
    return (float(np.degrees(np.arctan2(d[0], -d[2]))), float(np.degrees(np.arcsin(np.clip(d[1], -1, 1)))))


def split_intensity(intensity: Any) -> tuple[float, tuple[float, float, float]]:
    """(strength, colour): the brightest channel, and the RGB over it (each in [0, 1])."""
    rgb = np.asarray(intensity if intensity is not None else 1.0, np.float64).reshape(-1)
    rgb = np.repeat(rgb, 3) if rgb.size == 1 else rgb[:3]
    strength = float(rgb.max()) if rgb.size else 0.0
    if strength <= 0 or not np.isfinite(strength):
        return 0.0, (1.0, 1.0, 1.0)
    return strength, tuple(float(v) for v in np.clip(rgb / strength, 0.0, 1.0))


def light_label(light: dict, index: int) -> str:
    az, el = angles_of(light.get("direction", (0.0, 1.0, 0.0)))
    kind = "Lamp" if light.get("kind") == "lamp" else "Sun"
    return f"{kind} {index + 1}   az {az:.0f}°  el {el:.0f}°"


# --------------------------------------------------------------------------------------------
# edits


def lamp_distance(light: dict, reference: np.ndarray) -> float | None:
    """A lamp's distance from the reference point (scene units), None without a position."""
    if light.get("position") is None:
        return None
    return float(np.linalg.norm(np.asarray(light["position"], np.float64) - reference))


def changed_light(light: dict, *, kind: str | None = None, direction: Sequence[float] | None = None,
                  strength: float | None = None, colour: Sequence[float] | None = None,
                  distance: float | None = None, reference: np.ndarray = np.zeros(3),
                  metres_per_unit: float | None = None) -> dict:
    """``light`` with what the user changed; a lamp keeps its distance from ``reference`` (the mean
    camera centre) as its direction turns, and a sun turned lamp stands NEW_LAMP_DISTANCE_M away.
    A lamp's measured radiant intensity follows its intensity's change, channel by channel."""
    out = dict(light)
    out["source"] = "user"
    if kind is not None:
        out["kind"] = kind
    if direction is not None:
        d = np.asarray(direction, np.float64)
        out["direction"] = [float(v) for v in d / max(float(np.linalg.norm(d)), 1e-300)]
    if strength is not None or colour is not None:
        old_s, old_c = split_intensity(out.get("intensity"))
        s = old_s if strength is None else float(strength)
        c = np.asarray(old_c if colour is None else colour, np.float64)
        new = c * s
        if out.get("radiant_intensity") is not None:
            old = np.asarray(out.get("intensity", 1.0), np.float64) * np.ones(3)
            ratio = np.where(old > 0, new / np.where(old > 0, old, 1.0), 0.0)
            out["radiant_intensity"] = [float(v) for v in np.asarray(out["radiant_intensity"]) * ratio]
        out["intensity"] = [float(v) for v in new]
    if out.get("kind") == "lamp":
        dist = distance if distance is not None else lamp_distance(out, reference)
        if dist is None:
            dist = NEW_LAMP_DISTANCE_M / (metres_per_unit or 1.0)
        d = np.asarray(out["direction"], np.float64)
        out["position"] = [float(v) for v in np.asarray(reference, np.float64) + dist * d]
    return out


def new_light(lights: list[dict]) -> dict:
    """A sun 45° up, forward; as bright as the brightest light there is (1 without one)."""
    strength = max((split_intensity(d.get("intensity"))[0] for d in lights), default=0.0) or 1.0
    return {"kind": "sun", "frame": "world", "source": "user",
            "direction": [float(v) for v in direction_from_angles(0.0, NEW_LIGHT_ELEVATION_DEG)],
            "intensity": [strength] * 3}


def lights_edit(doc, lights: list[dict], text: str, merge_key: str | None = None) -> ChangeSettings:
    """The undoable change of ``settings.lights`` to ``lights`` (each checked as the light stage
    reads it, so a bad value is refused now, not at the next Process)."""
    from panocomp.lighting.light import Light

    for i, d in enumerate(lights):
        try:
            Light.from_dict(d, f"settings.lights[{i}]")
        except InputError as exc:
            raise InputError(exc.message, doc.project.json_path) from None
    return change_settings(doc, text, merge_key, lights=[dict(d) for d in lights])


def ground_edit(doc, indices: Sequence[int] | None) -> ChangeSettings:
    """Re-fit the ground plane to the picked points of points.ply (None: find it automatically)."""
    if indices is None:
        return change_settings(doc, "Automatic ground plane", ground_selection=None)
    picked = sorted({int(i) for i in indices})
    if len(picked) < MIN_GROUND_POINTS:
        raise InputError(f"pick at least {MIN_GROUND_POINTS} floor points to fit the ground plane to "
                         f"({len(picked)} picked)")
    return change_settings(doc, f"Re-fit ground plane ({len(picked)} points)", ground_selection=picked)


def light_stale(project) -> tuple[bool, str | None]:
    """(whether Process would rebuild the light entry, why it cannot tell: the video is missing …)."""
    from .jobs import stale_stages

    try:
        return LIGHT_STAGE in stale_stages(project), None
    except InputError as exc:
        return True, str(exc)


__all__ = ["LightingState", "lighting_state", "editable", "direction_from_angles", "angles_of",
           "split_intensity", "light_label", "lamp_distance", "changed_light", "new_light",
           "lights_edit", "ground_edit", "light_stale", "MIN_GROUND_POINTS"]
