"""The project pipeline, one headless place for both faces (the CLI and the editor's workers):
which stage runs, on which inputs, under which cache key. Qt-free; it calls the libraries
(``sfm``, ``lighting``, ``engine``), which never import it."""
from .light_stage import build_light_outputs, light_result, run_light
from .process import run_process
from .stabilisation import stabilisation_for_project, stabilisation_for_video
from .stage_inputs import (LIGHT_STAGE, TRACK_STAGE, StageResult, light_key, light_params, probes_key,
                           project_cache, track_key, track_options, track_params)
from .track_stage import find_track_result, record_track_source, run_track

__all__ = ["run_process", "run_track", "run_light", "build_light_outputs", "find_track_result",
           "record_track_source", "light_result", "stabilisation_for_project", "stabilisation_for_video",
           "StageResult", "TRACK_STAGE", "LIGHT_STAGE", "track_key", "light_key", "probes_key",
           "track_params", "light_params", "track_options", "project_cache"]
