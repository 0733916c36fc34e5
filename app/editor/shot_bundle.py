"""Everything the viewport and the panels read from a project's stage results, read in one go
without GL and without Qt, so it can run on a background thread: the light entry (looked up
once, not once per panel), its world, the overlays' data, what the panels show (SceneInfo), the
compositor's shot (probes, lights, poses) and the objects' parsed models. Only the GL upload is
left for the UI thread (``Compositor(project, renderer, shot=..., models=...)``)."""
from __future__ import annotations

from dataclasses import dataclass, field

from panocomp.engine.errors import PanocompError

from .overlays import OverlayData, load_overlay_data
from .scene_info import SceneInfo, scene_info


@dataclass
class ShotBundle:
    project: object = None
    entry: object = None                   # the light entry (Path) or None before the light stage
    info: SceneInfo = field(default_factory=SceneInfo)
    overlay: OverlayData = field(default_factory=OverlayData)
    shot: object = None                    # app.pipeline.composite.Shot, or None
    models: dict = field(default_factory=dict)
    error: str = ""                        # why the results could not be read ("" when they could)
    after_settings: bool = False           # read after a settings edit (the last shot may stay)
    lighting: object = None                # light_edit.LightingState (the lighting panel), or None
    light_stale: tuple = (True, None)      # light_edit.light_stale: (Process would rebuild it, why not known)

    @property
    def world(self):
        return self.info.world


def read_bundle(project, objects=(), after_settings: bool = False) -> ShotBundle:
    """The bundle of ``project``'s current results; ``objects``: whose models to parse."""
    from panocomp.app.pipeline.composite import load_shot, read_models
    from panocomp.app.pipeline.light_stage import light_result

    out = ShotBundle(project=project, after_settings=after_settings)
    if project is None:
        return out
    try:
        out.entry = light_result(project)
    except (PanocompError, OSError, ValueError) as exc:
        out.error = f"Cannot read the processing results: {exc}"
    out.info = scene_info(project, entry=out.entry)
    out.lighting, out.light_stale = _lighting(project)
    if out.entry is None or out.info.world is None:
        return out
    out.overlay = load_overlay_data(project, entry=out.entry)
    try:
        out.shot = load_shot(project, out.entry)
    except (PanocompError, OSError, ValueError) as exc:
        out.error = f"Objects cannot be drawn: {exc}"
    out.models = read_models(project, objects)
    return out


def _lighting(project):
    from panocomp.app.pipeline import light_edit as le

    try:
        return le.lighting_state(project), le.light_stale(project)
    except (PanocompError, OSError, ValueError):
        return None, (True, None)


__all__ = ["ShotBundle", "read_bundle"]
