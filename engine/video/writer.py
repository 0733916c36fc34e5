"""H.264 MP4/MOV output with 360° metadata, written atomically.

Why atomic: a render takes minutes to hours; a crash or cancel must never leave a playable-looking
half file where the user expects the result. Frames go to a hidden temp file next to the target,
which is tagged as spherical (V1 + V2 boxes, see :mod:`.spherical_metadata`) and renamed into
place only by a successful :meth:`VideoWriter.close`.

A composite keeps its source's sound: :class:`AudioSource` names the time range of a file whose
audio packets are copied (re-encoded to AAC only when the container cannot hold the codec),
interleaved with the frames as they are written.
"""
from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import UsageError
from .spherical_metadata import STEREO_MODES, inject_in_place

_FORMATS = {".mp4": "mp4", ".m4v": "mp4", ".mov": "mov"}
_MP4_AUDIO = {"aac", "mp3", "ac3", "eac3", "opus", "alac", "flac"}
_COPYABLE_AUDIO = {"mp4": _MP4_AUDIO,
                   "mov": _MP4_AUDIO | {"pcm_s16le", "pcm_s16be", "pcm_s24le", "pcm_s24be", "pcm_s32le",
                                        "pcm_f32le"}}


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


@dataclass(frozen=True)
class AudioSource:
    """The audio of ``path`` from ``start`` to ``stop`` seconds (None: its end), both counted from
    that file's first video frame: what a writer puts beside frames taken from that range."""

    path: str | os.PathLike
    start: float = 0.0
    stop: float | None = None


class _AudioTrack:
    """One source's audio stream going into the output, packet by packet, up to a given time."""

    def __init__(self, container, fmt: str, source: AudioSource):
        from .probe import discard_other_streams, open_container

        self._src = open_container(source.path)
        audio = next(iter(self._src.streams.audio), None)
        self.stream = None
        if audio is None:
            self.close()
            return
        video = next(iter(self._src.streams.video), None)
        zero = float(video.start_time * video.time_base) if video is not None and video.start_time is not None else 0.0
        self._tb = audio.time_base
        self._begin = zero + float(source.start)
        self._end = math.inf if source.stop is None else zero + float(source.stop)
        self._copy = audio.codec_context.name in _COPYABLE_AUDIO[fmt]
        if self._copy:
            self.stream = container.add_stream_from_template(audio)
        else:  # the container cannot hold this codec: decode and re-encode as AAC
            self.stream = container.add_stream("aac", rate=audio.codec_context.sample_rate)
            self.stream.layout = audio.codec_context.layout
        discard_other_streams(self._src, audio)
        self._packets = (p for p in self._src.demux(audio) if p.pts is not None and p.size)
        self._pending = None
        self._offset = None            # source pts of the first packet kept: output time 0

    def mux_until(self, container, seconds: float | None) -> None:
        """Send every packet of the range that starts before ``seconds`` of output (None: all)."""
        if self.stream is None or self._packets is None:
            return
        while True:
            pkt = self._pending if self._pending is not None else next(self._packets, None)
            self._pending = None
            if pkt is None:
                break
            t = float(pkt.pts * self._tb)
            if t >= self._end:
                break
            if t + float((pkt.duration or 0) * self._tb) <= self._begin:
                continue
            if self._offset is None:
                self._offset = pkt.pts
            if seconds is not None and float((pkt.pts - self._offset) * self._tb) >= seconds:
                self._pending = pkt
                return
            self._send(container, pkt)
        self._packets = None           # the range is complete
        if not self._copy:
            for out in self.stream.encode(None):
                container.mux(out)

    def _send(self, container, pkt) -> None:
        if self._copy:
            pkt.pts -= self._offset
            if pkt.dts is not None:
                pkt.dts -= self._offset
            pkt.stream = self.stream
            container.mux(pkt)
            return
        for frame in pkt.decode():
            frame.pts = None           # the encoder counts samples from 0
            for out in self.stream.encode(frame):
                container.mux(out)

    def close(self) -> None:
        if self._src is not None:
            self._src.close()
            self._src = None


class VideoWriter:
    """Write (H, W, 3) uint8 RGB frames as H.264 yuv420p (CRF) into .mp4/.mov, with ``audio``
    (optional) copied from a source file's time range."""

    def __init__(self, path: str | os.PathLike, width: int, height: int, fps: float,
                 crf: int = 18, preset: str = "medium", spherical: bool = True,
                 stereo: str = "mono", audio: AudioSource | None = None):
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
        self._audio: _AudioTrack | None = None
        self._stack = contextlib.ExitStack()
        self._tmp = self._stack.enter_context(atomic_path(path))
        try:
            self._open(fmt, _rate(fps), int(crf), preset)
            if audio is not None:
                self._audio = _AudioTrack(self._container, fmt, audio)
                self._stack.callback(self._audio.close)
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

    @property
    def has_audio(self) -> bool:
        """Whether the output gets an audio stream (the source given has one)."""
        return self._audio is not None and self._audio.stream is not None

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
        if self._audio is not None:
            self._audio.mux_until(self._container, self._count / self.fps)

    def close(self) -> None:
        """Finish encoding, tag 360° metadata, and move the file into place."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            if self._audio is not None:
                self._audio.mux_until(self._container, None)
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
