"""The video decoded once, in a background thread, while the tracker already works on it.

Decoding (FFmpeg, swscale) and tracking (OpenCV, numpy) both release the GIL for most of their
work, so on a 2-core machine the decode hides behind the forward tracking pass instead of
preceding it. :class:`DecodingFrames` looks like an (N, H, W) uint8 array to the tracker:
``frames[i]`` waits until frame i is decoded. Decode errors (a damaged file) are raised in the
consumer, and a cancel or an error in the consumer stops the thread (``close``).
"""
from __future__ import annotations

import threading

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.progress import Progress

COLOUR_DOWNSAMPLE = 4
"""Point colours come from a copy of every frame at 1/4 of the working size."""


class DecodingFrames:
    """Grey frames at the working size (for the tracker) and small colour frames (point colours)."""

    def __init__(self, video, size: tuple[int, int], start: int = 0, stop: int | None = None,
                 progress: Progress | None = None, full_every: int = 0):
        """``full_every`` > 0: also keep every this-many-th frame grey at the video's own size
        (``full``, None elsewhere), decoded at full size and area-averaged to ``size``."""
        from panocomp.engine.video import VideoReader, probe_video

        self._size = tuple(size)
        self.full_every = 0
        if full_every > 0:
            info = probe_video(video)
            if (info.width, info.height) != self._size:
                self.full_every = int(full_every)
        self._reader = VideoReader(video, size=None if self.full_every else size)
        total = self._reader.frame_count
        stop = total if stop is None else min(stop, total)
        if stop - start < 1:
            self._reader.close()
            raise InputError(f"no frames to track in range [{start}, {stop})", video)
        self.video = video
        self.fps = self._reader.fps
        self.start, self.stop = start, stop
        n, h, w = stop - start, self._reader.height, self._reader.width
        if self.full_every:
            h, w = self._size[1], self._size[0]
        self.grey = np.empty((n, h, w), np.uint8)
        self.full: list[np.ndarray | None] = [None] * n
        self.small = np.empty((n, h // COLOUR_DOWNSAMPLE, w // COLOUR_DOWNSAMPLE, 3), np.uint8)
        self.shape = self.grey.shape
        self.dtype = self.grey.dtype
        self._progress = progress
        self._ready = 0
        self._error: BaseException | None = None
        self._stopping = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="panocomp-decode", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import cv2

        try:
            small_size = self.small.shape[2:0:-1]
            for i, frame in self._reader.frames(self.start, self.stop):
                j = i - self.start
                if self.full_every:
                    grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
                    cv2.resize(grey, self._size, dst=self.grey[j], interpolation=cv2.INTER_AREA)
                    if j % self.full_every == 0:
                        self.full[j] = grey
                else:
                    cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY, dst=self.grey[j])
                self.small[j] = cv2.resize(frame, small_size, interpolation=cv2.INTER_AREA)
                with self._cond:
                    self._ready = j + 1
                    self._cond.notify_all()
                if self._stopping or (self._progress is not None and self._progress.cancelled):
                    break
            else:
                if self._ready < len(self.grey):
                    raise InputError(f"the video ended after {self._ready} of {len(self.grey)} frames",
                                     self.video)
        except BaseException as exc:   # handed to the consumer, which raises it
            self._error = exc
        finally:
            self._reader.close()
            with self._cond:
                self._stopping = True
                self._cond.notify_all()

    def __len__(self) -> int:
        return len(self.grey)

    def __getitem__(self, i: int) -> np.ndarray:
        i = int(i)
        if not 0 <= i < len(self.grey):
            raise IndexError(f"frame {i} out of range ({len(self.grey)} frames)")
        with self._cond:
            while self._ready <= i and not self._stopping:
                self._cond.wait(0.5)
                if self._progress is not None:
                    self._progress.check()
        if self._ready <= i:
            self._raise()
        return self.grey[i]

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error
        raise InputError(f"decoding stopped at frame {self._ready}", self.video)

    def wait(self) -> "DecodingFrames":
        """Every frame decoded (raises what the decoder raised)."""
        self._thread.join()
        if self._ready < len(self.grey) or self._error is not None:
            self._raise()
        return self

    def close(self) -> None:
        """Stop the decoder (cancel, or an error in the consumer) and wait for it."""
        with self._cond:
            self._stopping = True
        self._thread.join()

    def is_blank(self) -> bool:
        """Constant colour everywhere (a lens cap, a black export): nothing to track.

        A strided subsample decides it (the standard deviation of every pixel of a long video
        took seconds)."""
        step = max(1, len(self.grey) // 64)
        return float(self.grey[::step, ::4, ::4].std()) < 1.0

    def __enter__(self) -> "DecodingFrames":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
