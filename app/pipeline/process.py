"""``panocomp process``: every preprocessing stage of a project in order, each skipped when its
inputs are unchanged. The editor's workers run the same stages (app.pipeline.jobs runs this
command as a worker process).

The order: the proxy first (one decode pass at low resolution: it makes scrubbing in the editor
smooth while the long stages run), then track (tracking + SfM), then light. A ``process``
progress stage counts the steps, so a listener sees when each one has finished.
"""
from __future__ import annotations

from panocomp.engine.progress import Progress, report

from .light_stage import run_light
from .proxy import ensure_proxy
from .stage_inputs import StageResult
from .track_stage import run_track

PROCESS_STEPS = ("proxy", "track", "light")


def run_process(project, progress: Progress | None = None) -> list[StageResult]:
    """The proxy, then track, then light; the track and light results in that order."""
    steps = progress.sub("process") if progress else None
    report(steps, 0, len(PROCESS_STEPS), "proxy")
    ensure_proxy(project, progress.sub("proxy") if progress else None)
    report(steps, 1, len(PROCESS_STEPS), "track")
    tr = run_track(project, progress.sub("track") if progress else None)
    report(steps, 2, len(PROCESS_STEPS), "light")
    lt = run_light(project, progress.sub("light") if progress else None, track=(tr.key, tr.path))
    report(steps, 3, len(PROCESS_STEPS), "done")
    return [tr, lt]
