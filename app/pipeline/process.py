"""``panocomp process``: every preprocessing stage of a project in order, each skipped when its
inputs are unchanged. The editor's workers run the same stages (one per worker process)."""
from __future__ import annotations

from panocomp.engine.progress import Progress

from .light_stage import run_light
from .stage_inputs import StageResult
from .track_stage import run_track


def run_process(project, progress: Progress | None = None) -> list[StageResult]:
    """Track, then light; the results in that order."""
    tr = run_track(project, progress.sub("track") if progress else None)
    lt = run_light(project, progress.sub("light") if progress else None, track=(tr.key, tr.path))
    return [tr, lt]
