"""Exporting a project's composite video (the CLI's ``export``, the editor's export dialog):
every frame of a range composited with one renderer, encoded as H.264 with the source's audio.

The frames are decoded in order in a thread of their own while the compositor renders the
previous one (PyAV and GL release the GIL). Measured at 960×480 on two shared cores: without
objects (decode ≈ composite ≈ encode ≈ 5 ms a frame) 37–42 frames/s against 30–34 decoding in
turn on a quiet machine, no difference under load; with an object the render dominates (≈ 90 ms a
frame) and it makes none either. The output is written to a temp file renamed into place only
when the last frame is in: cancel (``Progress.cancel()``, Ctrl+C) or any error leaves no file.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from panocomp.engine.errors import UsageError
from panocomp.engine.progress import Progress, report

from .composite import PERSPECTIVE_SIZE, Compositor, View

READ_AHEAD = 4                     # frames decoded ahead of the one being composited


@dataclass(frozen=True)
class ExportPlan:
    """What an export writes: ``view``, frames ``first``..``last`` (inclusive), H.264 ``crf``."""

    out: Path
    view: View
    first: int
    last: int
    crf: int

    @property
    def frames(self) -> range:
        return range(self.first, self.last + 1)


@dataclass(frozen=True)
class ExportResult:
    """What was written; ``seconds``: the whole export's wall time, loading the shot included."""

    path: Path
    frames: int
    size: tuple[int, int]
    fps: float
    audio: bool                   # the source's audio was kept (False: the source has none)
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else math.inf


def plan_export(project, out, projection: str | None = None, size: tuple[int, int] | None = None,
                view_deg: tuple[float, float, float] | None = None, stabilised: bool = False,
                crf: int | None = None, frames: tuple[int | None, int | None] | None = None) -> ExportPlan:
    """The project's ``settings.export`` with what the caller gives instead (None: the settings').

    ``view_deg``: (yaw, pitch, horizontal fov) in degrees of a perspective view. ``frames``: first
    and last frame, inclusive (either None: the settings' or the clip's end).
    """
    ex = project.settings.export
    out = Path(out)
    if not out.parent.is_dir():
        raise UsageError(f"the output folder {out.parent} does not exist")
    if ex.fps is not None and abs(float(ex.fps) - float(project.video_info.get("fps", ex.fps))) > 1e-3:
        raise UsageError(f"settings.export.fps is {ex.fps:g}, but an export keeps the video's rate "
                         f"({project.video_info['fps']:g} fps): set it to null")
    projection = projection or ("perspective" if view_deg is not None else ex.projection)
    if projection not in ("equirect", "perspective"):
        raise UsageError(f"projection must be 'equirect' or 'perspective', not {projection!r}")
    if size is None and ex.width is not None:
        size = (ex.width, ex.height or _even(ex.width / 2 if projection == "equirect" else ex.width * 9 / 16))
    if size is not None and (size[0] % 2 or size[1] % 2 or min(size) < 2):
        raise UsageError(f"the output size must be even (H.264), not {size[0]}x{size[1]}")
    if projection == "perspective":
        yaw, pitch, fov = view_deg if view_deg is not None else (ex.perspective.yaw_deg, ex.perspective.pitch_deg,
                                                                 ex.perspective.fov_deg)
        view = View("perspective", tuple(size or PERSPECTIVE_SIZE), math.radians(yaw), math.radians(pitch),
                    math.radians(fov), stabilised)
    else:
        view = View("equirect", None if size is None else tuple(size), stabilised=stabilised)
    n = _frame_count(project)
    first, last = frames if frames is not None else (None, None)
    first = ex.in_frame if first is None else first
    last = (ex.out_frame if ex.out_frame is not None else n - 1) if last is None else last
    if not 0 <= first <= last < n:
        raise UsageError(f"frames {first}:{last} are not a range inside the video (frames 0:{n - 1})")
    return ExportPlan(out, view, int(first), int(last), int(ex.crf if crf is None else crf))


def _even(x: float) -> int:
    return max(2, 2 * int(round(x / 2)))


def _frame_count(project) -> int:
    """From the project's cached video info (a scan of a long file takes seconds); the export
    checks the range against the reader's own count again."""
    count = project.video_info.get("frame_count")
    if count:
        return int(count)
    from panocomp.engine.video import VideoReader

    with VideoReader(project.video_path) as reader:
        return reader.frame_count


def composited_frames(compositor: Compositor, reader, plan: ExportPlan,
                      progress: Progress | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, (H, W, 3) uint8 RGB) of the plan's frames, exactly as they go to the encoder."""
    total = len(plan.frames)
    report(progress, 0, total, "compositing")
    for k, (i, video_frame) in enumerate(read_ahead(reader.frames(plan.first, plan.last + 1))):
        yield i, compositor.composite(i, video_frame, plan.view)
        report(progress, k + 1, total, f"frame {i}")


def read_ahead(frames: Iterator, depth: int = READ_AHEAD) -> Iterator:
    """``frames``'s items, produced by a thread up to ``depth`` ahead of the consumer. The thread
    is joined before this generator ends (also when it is closed early), so the iterator's
    decoder is never closed under it."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def produce() -> None:
        try:
            for item in frames:
                while not stop.is_set():
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(done)
        except BaseException as exc:  # re-raised in the consumer
            q.put(exc)

    thread = threading.Thread(target=produce, name="export-decode", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is done:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while thread.is_alive():
            try:
                q.get(timeout=0.1)
            except queue.Empty:
                pass
        thread.join()


def export_video(project, plan: ExportPlan, progress: Progress | None = None,
                 compositor: Compositor | None = None) -> ExportResult:
    """Write the plan's composite video (the source's audio of those frames kept) atomically.

    ``compositor``: one already holding the project's shot (its renderer and models), else one
    is made for this export and released after it.
    """
    from panocomp.engine.video import AudioSource, VideoReader, VideoWriter

    t0 = time.perf_counter()
    own = compositor is None
    comp = Compositor(project) if own else compositor
    try:
        with VideoReader(project.video_path) as reader:
            if plan.last >= reader.frame_count:
                raise UsageError(f"frames {plan.first}:{plan.last} are not a range inside the video "
                                 f"(frames 0:{reader.frame_count - 1})")
            fps = reader.fps
            w, h = _output_size(plan.view, reader)
            audio = AudioSource(project.video_path, plan.first / fps, (plan.last + 1) / fps)
            with VideoWriter(plan.out, w, h, fps, crf=plan.crf, spherical=plan.view.projection == "equirect",
                             audio=audio) as writer:
                for _, frame in composited_frames(comp, reader, plan, progress):
                    writer.write(frame)
                has_audio = writer.has_audio
    finally:
        if own:
            comp.close()
    return ExportResult(plan.out, len(plan.frames), (w, h), fps, has_audio, time.perf_counter() - t0)


def _output_size(view: View, reader) -> tuple[int, int]:
    if view.size is not None:
        return tuple(view.size)
    if view.projection == "perspective":
        return PERSPECTIVE_SIZE
    return reader.width, reader.height


__all__ = ["ExportPlan", "ExportResult", "plan_export", "export_video", "composited_frames", "read_ahead",
           "READ_AHEAD"]
