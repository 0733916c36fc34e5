"""The play head in motion, shared by the timeline and the viewport: play / pause at the video's
rate, frame steps and seeks, and the video frames to show, decoded on app.pipeline.frame_source's
thread and handed to the UI thread by a queued signal (the UI never waits for a decoder).

Playing follows the wall clock: the frame due is ``anchor + ⌊(now − t0) · fps⌋``; when decoding
falls behind, the newest decoded frame up to it is shown and the ones between are dropped, so a
slow machine shows fewer frames, never a slower clock. The document's frame is the play head:
while playing it is the frame on screen; a seek (scrub, step, a click on the timeline) moves it at
once and the frame follows — the proxy's while scrubbing, the full frame when the scrub rests or
ends. Anyone else setting the document's frame is followed like a seek.
"""
from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QCoreApplication, QObject, Qt, QTimer, Signal

from panocomp.app.pipeline.frame_source import FrameSource
from panocomp.app.pipeline.proxy import proxy_path

from .document_binding import DocumentBinding

DROP_SEARCH = 12        # frames back from the one due that playing may show instead of it


class Playback(QObject):
    """``frame_ready(index, rgb, is_proxy)``: a frame to show (UI thread); ``playing_changed(bool)``.
    ``Playback.shared(context)`` is the one the window's parts share."""

    frame_ready = Signal(int, object, bool)
    playing_changed = Signal(bool)
    _arrived = Signal(int, object, bool)      # from the decode thread, queued to ours
    _failed = Signal(str)

    def __init__(self, context, parent: QObject | None = None, cache_frames: int = 24):
        super().__init__(parent if parent is not None else context)
        self.context = context
        self.cache_frames = cache_frames
        self.source: FrameSource | None = None
        self._frame = 0                       # the play head (== document.frame)
        self._shown: int | None = None        # the frame index of current_image()
        self._shown_proxy = False
        self._image: np.ndarray | None = None
        self._scrubbing = False
        self._playing = False
        self._anchor = (0, 0.0)               # (frame, monotonic time) the clock counts from
        self._setting_frame = False
        self._has_proxy = False
        self.frames_shown = 0                 # frames delivered while playing (for measuring)
        self.frames_dropped = 0
        self._timer = QTimer(self)
        self._timer.setTimerType(Qt.PreciseTimer)
        self._timer.timeout.connect(self._tick)
        self._arrived.connect(self._on_arrived, Qt.QueuedConnection)
        self._failed.connect(self._on_failed, Qt.QueuedConnection)
        app = QCoreApplication.instance()
        if app is not None:
            app.aboutToQuit.connect(self.close)
        self._binding = DocumentBinding(context, self, {
            "frame_changed": self._document_frame, "results_changed": self._results_changed,
        }, on_document=self._document_replaced)

    @classmethod
    def shared(cls, context) -> "Playback":
        """The context's playback (made on first use)."""
        return context.shared(cls)

    # -- state ----------------------------------------------------------------------------------

    @property
    def document(self):
        return self.context.document

    @property
    def fps(self) -> float:
        return self.document.fps if self.document is not None else 30.0

    @property
    def frame_count(self) -> int:
        return self.document.frame_count if self.document is not None else 1

    @property
    def has_proxy(self) -> bool:
        return self._has_proxy

    def current_frame(self) -> int:
        """The play head."""
        return self._frame

    def current_image(self) -> np.ndarray | None:
        """The last frame delivered (RGB uint8, read-only); ``shown_frame`` says which it is."""
        return self._image

    @property
    def shown_frame(self) -> int | None:
        return self._shown

    @property
    def shown_is_proxy(self) -> bool:
        return self._shown_proxy

    def is_playing(self) -> bool:
        return self._playing

    # -- the video source -----------------------------------------------------------------------

    def _document_replaced(self, doc) -> None:
        self.pause()
        self._frame = 0 if doc is None else doc.frame
        self._shown, self._image = None, None
        self.reload()

    def reload(self) -> None:
        """Reopen the video (and its proxy): after the video was re-located or a proxy made."""
        self._close_source()
        doc = self.document
        if doc is None:
            return
        video = doc.project.video_path
        proxy = proxy_path(doc.project)
        self._has_proxy = proxy is not None
        self.source = FrameSource(video, proxy, cache_frames=self.cache_frames,
                                  on_frame=self._from_decoder, on_error=self._error_from_decoder)
        self._request(self._frame, False)

    def _results_changed(self) -> None:
        if not self._has_proxy and self.document is not None and proxy_path(self.document.project) is not None:
            self.reload()                    # processing just made the proxy: scrub with it

    def _close_source(self) -> None:
        if self.source is not None:
            self.source.close()
            self.source = None

    def close(self) -> None:
        self.pause()
        self._close_source()

    def _from_decoder(self, index: int, image: np.ndarray, is_proxy: bool) -> None:   # decode thread
        self._arrived.emit(index, image, is_proxy)

    def _error_from_decoder(self, message: str) -> None:                              # decode thread
        self._failed.emit(message)

    def _on_failed(self, message: str) -> None:
        self.context.error.emit(message)

    # -- play / pause ---------------------------------------------------------------------------

    def play(self) -> None:
        if self._playing or self.document is None:
            return
        if self._frame >= self.frame_count - 1:
            self.seek(0)                     # at the end: play from the start
        self._playing = True
        self._scrubbing = False
        self._anchor = (self._frame, time.monotonic())
        self._timer.start(max(2, min(10, int(500.0 / self.fps))))
        self.playing_changed.emit(True)

    def pause(self) -> None:
        if not self._playing:
            return
        self._playing = False
        self._timer.stop()
        self.playing_changed.emit(False)
        self._request(self._frame, False)     # the full frame of where it stopped

    def toggle(self) -> None:
        self.pause() if self._playing else self.play()

    def step(self, delta: int) -> None:
        """``delta`` frames on (back when negative); pauses."""
        self.pause()
        self.seek(self._frame + int(delta))

    def seek(self, frame: int, scrubbing: bool = False) -> None:
        """Move the play head to ``frame`` (clamped); ``scrubbing``: the proxy is fine for now."""
        frame = min(max(int(frame), 0), self.frame_count - 1)
        self._scrubbing = bool(scrubbing)
        if self._playing:
            self._anchor = (frame, time.monotonic())
        self._set_head(frame)
        self._request(frame, scrubbing)

    def _set_head(self, frame: int) -> None:
        self._frame = frame
        if self.document is not None and self.document.frame != frame:
            self._setting_frame = True
            try:
                self.document.set_frame(frame)
            finally:
                self._setting_frame = False

    def _document_frame(self, frame: int) -> None:
        if not self._setting_frame and frame != self._frame:
            self.seek(frame)

    # -- frames in ------------------------------------------------------------------------------

    def _request(self, frame: int, scrubbing: bool) -> None:
        if self.source is None:
            return
        hit = self.source.request(frame, scrubbing)
        if hit is not None:
            self._show(*hit)

    def _show(self, index: int, image: np.ndarray, is_proxy: bool) -> None:
        if index == self._shown and (image is self._image or (is_proxy and not self._shown_proxy)):
            return                           # already shown; never trade a full frame for its proxy
        self._shown, self._shown_proxy, self._image = index, bool(is_proxy), image
        self.frame_ready.emit(index, image, bool(is_proxy))

    def _on_arrived(self, index: int, image: np.ndarray, is_proxy: bool) -> None:
        if self._playing:
            due = self._due()
            if self._shown is not None and self._shown < index <= due and not is_proxy:
                self._play_show(index, image)
            return
        if index == self._frame:
            self._show(index, image, is_proxy)

    def _due(self) -> int:
        f0, t0 = self._anchor
        return min(f0 + int((time.monotonic() - t0) * self.fps), self.frame_count - 1)

    def _play_show(self, index: int, image: np.ndarray) -> None:
        if self._shown is not None and index > self._shown + 1:
            self.frames_dropped += index - self._shown - 1
        self.frames_shown += 1
        self._set_head(index)
        self._show(index, image, False)

    def _tick(self) -> None:
        if not self._playing or self.source is None:
            return
        due = self._due()
        if due != self._frame and (self._shown is None or due > self._shown):
            hit = self.source.request(due, False)
            if hit is not None:
                self._play_show(hit[0], hit[1])
            else:                            # decoding is behind: the newest frame it has
                low = max(self._shown + 1 if self._shown is not None else due - DROP_SEARCH, due - DROP_SEARCH)
                for j in range(due - 1, low - 1, -1):
                    got = self.source.get(j)
                    if got is not None and not got[2]:
                        self._play_show(got[0], got[1])
                        break
        if due >= self.frame_count - 1 and self._shown == self.frame_count - 1:
            self.pause()                     # the last frame is on screen: stop there


__all__ = ["Playback"]
