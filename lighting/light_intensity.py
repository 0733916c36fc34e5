"""How bright a key light is: a light found as a clipped LDR blob holds only a lower bound of its
intensity. A lamp's is read from the falloff of the light it casts on the floor
(lighting.floor_falloff); otherwise, and for the sun, it is measured in the probes' HDR maps."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from panocomp.engine.geometry import angular_distance
from panocomp.engine.io import read_hdr_image

from .floor_falloff import fit_lamps_on_floor
from .key_light import energy_around, estimate_key_light
from .light import Light


def probe_maps(probes_dir: Path, probes_doc: dict) -> list[np.ndarray]:
    """The HDR maps of a probes.json document's probes, in its order."""
    return [read_hdr_image(probes_dir / pr["exr"]) for pr in probes_doc["probes"]]


def measure_intensities(lights: list[Light], probes_dir: Path, probes_doc: dict, floor_y: float | None = None,
                        maps: list[np.ndarray] | None = None) -> None:
    """A light found as a clipped LDR blob has no intensity: a lamp's is read from the falloff of
    the light it casts on the floor (``floor_y``, levelled world); otherwise, and for the sun, it
    is measured in the probes' HDR maps (``maps``, read from ``probes_dir`` when not given).
    Lights that already say where their intensity comes from are left alone."""
    maps = probe_maps(probes_dir, probes_doc) if maps is None else maps
    where = [np.asarray(pr["position"], np.float64) for pr in probes_doc["probes"]]
    itm = ", ".join(probes_doc["itm"])
    intensities_from_floor(lights, maps, where, floor_y, float(probes_doc.get("nadir_mask_deg", 20.0)))
    for lt in lights:
        if not lt.saturated or lt.intensity_source is not None:
            continue
        # a lamp is seen from each probe along its own ray (the sun along one direction)
        dirs = [lt.direction if lt.position is None else _unit(lt.position - c) for c in where]
        found = []
        for hdr, d in zip(maps, dirs):
            for c in estimate_key_light(hdr, max_lights=3):
                if angular_distance(c.direction, d) < np.deg2rad(3.0) and not c.saturated:
                    found.append(c.intensity)
                    break
        how = "the light found in"
        if not found:
            # the recovered map holds the light's energy without a peak to detect (a small sun the
            # learned model expands over a 2.8° cell): measure it over the light's disc
            lower = float(np.mean(lt.intensity))       # what the clipped LDR blob alone holds
            found = [e for e in (energy_around(m, d, lt.angular_radius) for m, d in zip(maps, dirs))
                     if float(np.mean(e)) > lower]
            how = "the light's disc in"
        if found:
            lt.intensity = np.median(np.array(found), axis=0)
            lt.intensity_source = f"{how} the probe HDR ({itm}), {len(found)} probe(s)"
            lt.intensity_measured = True
        else:
            lt.intensity_source = "clipped LDR: unknown (lower bound)"


def intensities_from_floor(lights: list[Light], maps: list[np.ndarray], where: list[np.ndarray],
                           floor_y: float | None, nadir_mask_deg: float) -> None:
    """Clipped lamps' intensities from the floor they light (lighting.floor_falloff; all the
    triangulated lamps are fitted together), where the floor is known and a lamp's falloff beats
    its clipped blob's lower bound in at least one probe."""
    lamps = [lt for lt in lights if lt.position is not None]
    if not lamps or floor_y is None:
        return
    positions = np.array([lt.position for lt in lamps])
    per_probe = [fit_lamps_on_floor(m, c, positions, floor_y, nadir_mask_deg) for m, c in zip(maps, where)]
    for k, lt in enumerate(lamps):
        if not lt.saturated or lt.intensity_source is not None:
            continue
        fits = [(fits[k], c) for fits, c in zip(per_probe, where) if fits[k] is not None]
        if not fits:
            continue
        radiant = np.median(np.array([f.radiant_intensity for f, _ in fits]), axis=0)
        at_probes = np.median(np.array([radiant / float(np.sum((lt.position - c) ** 2)) for _, c in fits]), axis=0)
        if float(np.mean(at_probes)) <= float(np.mean(lt.intensity)):
            continue                          # below what the clipped blob alone holds: not the lamp
        lt.intensity = at_probes
        lt.radiant_intensity = radiant
        lt.intensity_source = f"the falloff of its light on the floor, {len(fits)} probe(s)"
        lt.intensity_measured = True


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


__all__ = ["probe_maps", "measure_intensities", "intensities_from_floor"]
