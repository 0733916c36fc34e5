"""What each stage of a project reads: its input files and the parameters of its cache key.

``key = cache_key(stage, params, input files, upstream keys)`` (engine.project.StageCache): a stage
runs again only when one of these changed. Every default a key depends on is resolved here, so a
changed default also changes the key.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from panocomp.engine.errors import InputError

TRACK_STAGE = "track"
LIGHT_STAGE = "light"
PROBES = "probes"            # the part of a light entry that LIGHTS_ONLY settings leave unchanged
LIGHT_VERSION = 8            # bump when the light stage's outputs change meaning
SCHEMA_VERSION = 1           # of the JSON documents the stages write
RUN_FIRST = "run `panocomp process PROJECT` first"
LIGHTS_ONLY = ("lights", "max_lights")    # settings that change lights.json and nothing else


@dataclass
class StageResult:
    """One stage's outcome: its cache entry, and whether it was already there."""
    stage: str
    key: str
    path: Path
    skipped: bool
    summary: dict = field(default_factory=dict)


def project_cache(project):
    from panocomp.engine.project import StageCache

    return StageCache(project.cache_dir)


def check_video(project) -> Path:
    video = project.video_path
    if not video.is_file():
        raise InputError("the project's video is missing: put it back, or point \"video\" in "
                         "project.json at it", video)
    return video


def _setting_file(project, key: str, what: str) -> Path | None:
    """The file a setting names (relative to the project folder), or None when it is unset."""
    value = getattr(project.settings, key)
    if not value:
        return None
    p = project.resolve(str(value))
    if not p.is_file():
        raise InputError(f"{what} not found (settings.{key})", p)
    return p


def mask_path(project) -> Path | None:
    """The user's mask image (settings.mask), or None."""
    return _setting_file(project, "mask", "mask image")


def hdri_path(project) -> Path | None:
    """The user's HDR panorama (settings.hdri), or None."""
    return _setting_file(project, "hdri", "HDRI")


def response_file(project) -> Path | None:
    """The measured camera response file settings.camera_response names, or None (a curve)."""
    from panocomp.engine.camera_response import RESPONSE_FILES

    if Path(project.settings.camera_response).suffix.lower() not in RESPONSE_FILES:
        return None
    return _setting_file(project, "camera_response", "camera response file")


def camera_response(project):
    """The footage's camera response (engine.camera_response), as settings.camera_response says;
    ``auto`` reads the transfer tag that ``new`` recorded in video_info."""
    from panocomp.engine.camera_response import parse_response

    path = response_file(project)
    return parse_response(str(path) if path is not None else project.settings.camera_response,
                          transfer=project.video_info.get("transfer"))


def light_inputs(project) -> list[Path]:
    """The files the light stage hashes: :func:`stage_inputs`, the HDRI and the response file."""
    extra = [p for p in (hdri_path(project), response_file(project)) if p is not None]
    return stage_inputs(project) + extra


def stage_inputs(project) -> list[Path]:
    """The files both stages hash: the video, and the mask when there is one."""
    mask = mask_path(project)
    return [check_video(project)] + ([mask] if mask is not None else [])


def probe_nadir_deg(project) -> float:
    from panocomp.lighting.probes import DEFAULT_NADIR_MASK_DEG

    v = project.settings.nadir_mask_deg
    return float(DEFAULT_NADIR_MASK_DEG if v is None else v)


def track_options(project):
    """The sfm.params.TrackOptions ``panocomp process`` tracks the project's video with."""
    from panocomp.sfm.params import DEFAULT_WORKING_WIDTH, TrackOptions

    s = project.settings
    mask = mask_path(project)
    opts = TrackOptions(working_width=s.working_width or DEFAULT_WORKING_WIDTH,
                        camera_height=s.camera_height_m,
                        nadir_mask_deg=float(s.track_nadir_mask_deg),
                        mask_path=None if mask is None else str(mask), force=True)
    opts.tracking.full_res = bool(s.full_resolution)
    return opts


def track_params(project) -> dict:
    """The params of the track stage's cache key (every option that changes its result)."""
    opts = track_options(project)
    return {"working_width": opts.working_width, "camera_height": opts.camera_height,
            "nadir_mask_deg": opts.nadir_mask_deg, "mask": opts.mask_path is not None,
            "tracking": opts.tracking.to_dict(), "sfm": opts.sfm.to_dict()}


def light_params(project) -> dict:
    """The params of the light stage's cache key; ``auto`` ITM is keyed by what it runs now (the
    benchmark's winner changes with the model)."""
    from panocomp.lighting.itm.api import resolve_auto
    from panocomp.lighting.prefilter import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS
    from panocomp.lighting.probes import DEFAULT_PROBE_WIDTH

    s = project.settings
    extra = {"hdri": True} if hdri_path(project) is not None else {}    # absent: old keys stay valid
    response = camera_response(project).name
    if response != "srgb":
        extra["camera_response"] = response
    return {"version": LIGHT_VERSION, "probe_segments": s.probe_segments,
            "camera_height_m": s.camera_height_m,
            "nadir_mask_deg": probe_nadir_deg(project),
            "mask": mask_path(project) is not None,
            "ground_selection": s.ground_selection,
            "lights": s.lights,
            "max_lights": s.max_lights,
            "probe_width": s.probe_width or DEFAULT_PROBE_WIDTH,
            "itm_method": s.itm_method,
            "level": s.level,
            "itm_resolved": resolve_auto() if s.itm_method == "auto" else s.itm_method,
            "ggx": [DEFAULT_LEVELS, DEFAULT_BASE_WIDTH], **extra}


def track_key(project, progress=None) -> str:
    return project_cache(project).key(TRACK_STAGE, track_params(project), stage_inputs(project),
                                      progress=progress)


def light_key(project, track: str, progress=None) -> str:
    return project_cache(project).key(LIGHT_STAGE, light_params(project), light_inputs(project),
                                      upstream=[track], progress=progress)


def probes_key(project, track: str) -> str:
    """What a light entry's probes depend on: its key's inputs less :data:`LIGHTS_ONLY`, so that
    placing or re-estimating lights reuses the probes (their inverse tone mapping is the slow part)."""
    params = {k: v for k, v in light_params(project).items() if k not in LIGHTS_ONLY}
    return project_cache(project).key(PROBES, params, light_inputs(project), upstream=[track])
