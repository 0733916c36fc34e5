"""H.264 MP4/MOV output with 360° metadata, written atomically.

Why atomic: a render takes minutes to hours; a crash or cancel must never leave a playable-looking
half file where the user expects the result. Frames go to a hidden temp file next to the target,
which is tagged as spherical (V1 + V2 boxes, see :mod:`.spherical_metadata`) and renamed into
place only by a successful :meth:`VideoWriter.close`.
"""
from __future__ import annotations

import contextlib
import os
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import UsageError
from .spherical_metadata import STEREO_MODES, inject_in_place

_FORMATS = {".mp4": "mp4", ".m4v": "mp4", ".mov": "mov"}


def _rate(fps: float | Fraction) -> Fraction:
    """Exact rate for common NTSC values (29.97 → 30000/1001), else a close small fraction."""
    if isinstance(fps, Fraction):
        return fps
    fps = float(fps)
    for base in (24, 30, 48, 60, 120, 240):
        ntsc = Fraction(base * 1000, 1001)
        if abs(fps - float(ntsc)) < 5e-4:
            return ntsc
    return Fraction(fps).limit_denominator(1001)


class VideoWriter:
    """Write (H, W, 3) uint8 RGB frames as H.264 yuv420p (CRF) into .mp4/.mov."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float,
                 crf: int = 18, preset: str = "medium", spherical: bool = True,
                 stereo: str = "mono"):
        path = Path(path)
        fmt = _FORMATS.get(path.suffix.lower())
        if fmt is None:
            raise UsageError(f"the output must be an .mp4 or .mov file, not {path.suffix or 'no extension'!r}", path)
        if int(width) != width or int(height) != height or width <= 0 or height <= 0:
            raise UsageError(f"video size must be positive integers, not {width}×{height}")
        if width % 2 or height % 2:
            raise UsageError(f"H.264 yuv420p needs even width and height, not {width}×{height}; "
                             "choose an even output size")
        if not fps or fps <= 0:
            raise UsageError(f"fps must be positive, not {fps}")
        if stereo not in STEREO_MODES:
            raise UsageError(f"stereo must be one of {sorted(STEREO_MODES)}, not {stereo!r}")
        if not 0 <= int(crf) <= 51:
            raise UsageError(f"crf must be in 0..51, not {crf}")
        self.path = path
        self.width, self.height = int(width), int(height)
        self.fps = float(fps)
        self._spherical = spherical
        self._stereo = stereo
        self._count = 0
        self._stack = contextlib.ExitStack()
        self._tmp = self._stack.enter_context(atomic_path(path))
        try:
            self._open(fmt, _rate(fps), int(crf), preset)
        except BaseException:
            self._stack.close()  # removes the temp file
            raise

    def _open(self, fmt: str, rate: Fraction, crf: int, preset: str) -> None:
        import av
        from av.video.reformatter import VideoReformatter

        self._container = av.open(str(self._tmp), mode="w", format=fmt)
        stream = self._container.add_stream("libx264", rate=rate)
        stream.width, stream.height = self.width, self.height
        stream.pix_fmt = "yuv420p"
        cc = stream.codec_context
        cc.time_base = Fraction(1, 1) / rate
        # BT.709, limited range, tagged: what players assume for HD, and the reader honours the tag.
        cc.colorspace = 1
        cc.color_primaries = 1
        cc.color_trc = 1
        cc.color_range = 1
        cc.options = {"crf": str(crf), "preset": preset}
        self._stream = stream
        self._time_base = cc.time_base
        self._reformatter = VideoReformatter()

    @property
    def frames_written(self) -> int:
        return self._count

    def write(self, frame_rgb: np.ndarray) -> None:
        """Append one frame; (height, width, 3) uint8 RGB."""
        import av

        if self._container is None:
            raise ValueError("VideoWriter is closed")
        a = np.asarray(frame_rgb)
        if a.shape != (self.height, self.width, 3):
            raise ValueError(f"frame has shape {a.shape}, expected ({self.height}, {self.width}, 3)")
        if a.dtype != np.uint8:
            raise ValueError(f"frame dtype is {a.dtype}, expected uint8")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(a), format="rgb24")
        yuv = self._reformatter.reformat(frame, format="yuv420p", dst_colorspace="ITU709",
                                         dst_color_range="MPEG")
        yuv.pts = self._count
        yuv.time_base = self._time_base
        for packet in self._stream.encode(yuv):
            self._container.mux(packet)
        self._count += 1

    def close(self) -> None:
        """Finish encoding, tag 360° metadata, and move the file into place."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            self._container.close()
            self._container = None
            if self._count == 0:
                raise ValueError(f"no frames were written to {self.path}")
            if self._spherical:
                inject_in_place(self._tmp, self._stereo)
        except BaseException as exc:
            self._abort(exc)
            raise
        self._stack.close()  # fsync + rename

    def _abort(self, exc: BaseException | None = None) -> None:
        if self._container is not None:
            with contextlib.suppress(Exception):
                self._container.close()
            self._container = None
        exc = exc or RuntimeError("aborted")
        with contextlib.suppress(BaseException):
            self._stack.__exit__(type(exc), exc, exc.__traceback__)

    def abort(self) -> None:
        """Drop everything written so far; the target is not created (or left as it was)."""
        self._abort()

    def __del__(self) -> None:  # pragma: no cover - a writer dropped without close(): no stray temp
        if getattr(self, "_container", None) is not None:
            self._abort()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort(exc)
