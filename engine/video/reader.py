"""Frame-exact video decoding: ``read(N)`` returns exactly the frame sequential decoding gives as N.

Why a timestamp table instead of ``N / fps`` arithmetic: real files start at pts ≠ 0, carry
B-frames (decode order ≠ display order), use millisecond time bases (Matroska) or drop samples
behind an edit list. :func:`scan_video` lists the pts of every frame that exists, sorted; frame N
*is* ``pts[N]``. ``read`` seeks to the keyframe at or before N and decodes forward until that pts,
falling back to an earlier keyframe and finally to the file start if a seek lands late.
"""
from __future__ import annotations

import os
import weakref
from typing import Iterator

import numpy as np

from ..errors import InputError
from .probe import VideoInfo, _frame_pts, discard_other_streams, iter_decoded, open_container, scan_video

_EYES = ("top", "bottom")


class _Decoder:
    """One open container positioned somewhere in the video stream, moved by :meth:`goto`."""

    def __init__(self, path: str, scan):
        self._path = path
        self._scan = scan
        self._index_of = {int(p): i for i, p in enumerate(scan.pts)}
        self._container = None
        self._stream = None
        self._it: Iterator | None = None
        self.last: int | None = None  # index of the frame last returned (decoder is just past it)
        self._open()

    def _open(self) -> None:
        self.close()
        self._container = open_container(self._path)
        self._stream = self._container.streams[self._scan.stream_index]
        self._stream.thread_type = "AUTO"
        discard_other_streams(self._container, self._stream)
        self._it = self._decode()
        self.last = None

    def close(self) -> None:
        if self._it is not None:
            self._it.close()
            self._it = None
        if self._container is not None:
            self._container.close()
            self._container = None

    def _decode(self) -> Iterator[tuple[int, object]]:
        """(frame index, av frame) in display order from the current position; -1: not a frame."""
        for frame in iter_decoded(self._container, self._stream):
            p = _frame_pts(frame)
            yield (self._index_of.get(int(p), -1) if p is not None else -1), frame

    def _seek_key(self, k: int) -> None:
        """Position at keyframe number ``k`` (0: the file start, by reopening — always exact)."""
        if k <= 0:
            self._open()
            return
        import av

        if self._it is not None:
            self._it.close()
        key_pts = int(self._scan.pts[self._scan.key_index[k]])
        try:
            self._container.seek(key_pts, stream=self._stream, backward=True)
        except av.FFmpegError:  # a demuxer that cannot seek: decode from the start instead
            self._open()
            return
        self._it = self._decode()
        self.last = None

    def _advance(self, n: int):
        """Decode forward to frame ``n``; None if the stream passes it or ends first."""
        for idx, frame in self._it:
            if idx < 0 or idx < n:
                continue
            self.last = idx
            return frame if idx == n else None
        self.last = None
        return None

    def goto(self, n: int):
        """The av frame with index ``n`` (decoding forward if that is cheaper than seeking)."""
        keys = self._scan.key_index
        k = int(np.searchsorted(keys, n, side="right")) - 1
        if self.last is not None and self.last < n and keys[k] <= self.last + 1:
            frame = self._advance(n)
            if frame is not None:
                return frame
        for attempt in dict.fromkeys((k, k - 1, 0)):
            if attempt < 0:
                continue
            self._seek_key(attempt)
            frame = self._advance(n)
            if frame is not None:
                return frame
        raise InputError(f"frame {n} cannot be decoded (the video is damaged)", self._path)


class VideoReader:
    """Random access (``read``) and sequential (``frames``/``chunks``) RGB frames of one video.

    ``size=(w, h)`` decodes at another resolution through swscale (area filter when shrinking);
    ``eye="top"|"bottom"`` keeps one half of a top-bottom stereo frame.
    """

    def __init__(self, path: str | os.PathLike, size: tuple[int, int] | None = None,
                 eye: str | None = None):
        if eye is not None and eye not in _EYES:
            raise ValueError(f"eye must be 'top', 'bottom' or None, not {eye!r}")
        self._path = os.fspath(path)
        self._scan = scan_video(self._path)
        info = self._scan.info
        self._eye = eye
        if size is None:
            out_w, out_h = info.width, (info.height // 2 if eye else info.height)
        else:
            out_w, out_h = (int(v) for v in size)
            if out_w <= 0 or out_h <= 0 or (out_w, out_h) != tuple(size):
                raise ValueError(f"size must be two positive integers (width, height), not {size!r}")
        self._out = (out_w, out_h)
        # swscale target: with an eye, scale the whole stacked frame, then keep one half.
        if eye is not None and size is None:
            self._conv = (info.width, info.height)
        else:
            self._conv = (out_w, out_h * 2 if eye else out_h)
        shrink = self._conv[0] * self._conv[1] < info.width * info.height
        self._interp = "AREA" if shrink else "BILINEAR"
        self._reformatter = None
        self._main: _Decoder | None = None
        self._live: weakref.WeakSet = weakref.WeakSet()
        self._closed = False

    # -- properties

    @property
    def info(self) -> VideoInfo:
        return self._scan.info

    @property
    def width(self) -> int:
        return self._out[0]

    @property
    def height(self) -> int:
        return self._out[1]

    @property
    def frame_count(self) -> int:
        return self._scan.info.frame_count

    @property
    def fps(self) -> float:
        return self._scan.info.fps

    def __len__(self) -> int:
        return self.frame_count

    # -- conversion

    def _to_rgb(self, frame) -> np.ndarray:
        from av.video.reformatter import VideoReformatter

        if self._reformatter is None:
            self._reformatter = VideoReformatter()
        w, h = self._conv
        same = (frame.width, frame.height) == (w, h)
        rgb = self._reformatter.reformat(frame, w, h, "rgb24",
                                         interpolation=None if same else self._interp,
                                         src_color_range=frame.color_range or None)
        arr = rgb.to_ndarray()
        if self._eye is not None:
            half = self._out[1]
            arr = arr[:half] if self._eye == "top" else arr[arr.shape[0] - half:]
        return np.ascontiguousarray(arr)

    # -- access

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("VideoReader is closed")

    def _norm_index(self, index: int) -> int:
        n = self.frame_count
        i = int(index)
        if i != index:
            raise TypeError(f"frame index must be an integer, not {index!r}")
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"frame {index} out of range (video has {n} frames)")
        return i

    def read(self, index: int) -> np.ndarray:
        """Exactly frame ``index`` (negative counts from the end) as (H, W, 3) uint8 RGB."""
        self._check_open()
        i = self._norm_index(index)
        if self._main is None:
            self._main = _Decoder(self._path, self._scan)
        return self._to_rgb(self._main.goto(i))

    def _range(self, start: int, stop: int | None, step: int) -> range:
        if int(step) != step or step < 1:
            raise ValueError(f"step must be a positive integer, not {step!r}")
        n = self.frame_count
        stop = n if stop is None else min(int(stop), n)
        start = int(start)
        if start < 0:
            raise ValueError(f"start must be >= 0, not {start}")
        return range(start, stop, int(step))

    def frames(self, start: int = 0, stop: int | None = None,
               step: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """(index, frame) for ``range(start, stop, step)``, decoded in one forward pass.

        Has its own decoder, so it may be interleaved with :meth:`read` or other iterators.
        """
        self._check_open()
        wanted = self._range(start, stop, step)
        gen = self._iter_frames(wanted)
        self._live.add(gen)
        return gen

    def _iter_frames(self, wanted: range) -> Iterator[tuple[int, np.ndarray]]:
        if len(wanted) == 0:
            return
        decoder = _Decoder(self._path, self._scan)
        try:
            for i in wanted:
                yield i, self._to_rgb(decoder.goto(i))
        finally:
            decoder.close()

    def chunks(self, size: int, start: int = 0, stop: int | None = None,
               step: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """(first index, (k, H, W, 3) uint8) blocks of up to ``size`` frames; only one block in memory."""
        if int(size) != size or size < 1:
            raise ValueError(f"chunk size must be a positive integer, not {size!r}")
        self._check_open()
        wanted = self._range(start, stop, step)
        gen = self._iter_chunks(int(size), wanted)
        self._live.add(gen)
        return gen

    def _iter_chunks(self, size: int, wanted: range) -> Iterator[tuple[int, np.ndarray]]:
        block: np.ndarray | None = None
        first, k = 0, 0
        for i, frame in self._iter_frames(wanted):
            if block is None:
                block = np.empty((size, self.height, self.width, 3), dtype=np.uint8)
                first, k = i, 0
            block[k] = frame
            k += 1
            if k == size:
                yield first, block
                block = None
        if block is not None:
            yield first, block[:k]

    def close(self) -> None:
        """Release the decoders (also those of unfinished ``frames``/``chunks`` iterators)."""
        for gen in list(self._live):
            gen.close()
        self._live = weakref.WeakSet()
        if self._main is not None:
            self._main.close()
            self._main = None
        self._closed = True

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort on forgotten readers
        try:
            if self._main is not None:
                self._main.close()
        except Exception:
            pass
