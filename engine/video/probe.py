"""What a video file is: size, exact frame count, rate, codec, 360° metadata, projection guess.

Every later stage trusts ``frame_count`` and the frame-index ↔ timestamp table built here, so the
count is never taken from the container's header alone: the video stream's packets are demuxed
(no decoding; fast) and counted, which also covers fragmented MP4 / DASH and Matroska files whose
headers say 0. The first frame is decoded to prove the codec works; when the demux hit an error or
damaged packets (a truncated file), the last GOP is decoded too and frames that do not decode are
dropped from the count.

Cost: one read of the video stream's bytes (~500 MB/s from cache) plus decoding until the first
frame; no full decode.
"""
from __future__ import annotations

import math
import os
import struct
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Iterator

import numpy as np

from ..camera_response import auto_curve
from ..errors import InputError
from .spherical_metadata import read_spherical_metadata

# Demuxers that hold one still image (a PNG renamed .mp4 opens as png_pipe) or text shown as video.
_NOT_VIDEO_FORMATS = {"image2", "tty", "bin", "ico", "webp", "lavfi"}
_EQUIRECT_ASPECT = (1.9, 2.1)
_STEREO_TB_ASPECT = (0.9, 1.1)


@dataclass
class ProjectionGuess:
    """The projection the frame shape (and any 360° metadata) suggests, with a human reason."""

    kind: str  # "equirectangular" | "stereo_top_bottom" | "unknown"
    aspect: float
    message: str


@dataclass
class VideoInfo:
    """One video file's facts, as the CLI (`panocomp info`) and every stage need them."""

    path: str
    width: int
    height: int
    fps: float
    frame_count: int
    duration_s: float
    codec: str
    pix_fmt: str
    bit_rate: int | None
    container: str
    has_audio: bool
    spherical: dict = field(default_factory=dict)
    projection: ProjectionGuess = field(default_factory=lambda: ProjectionGuess("unknown", 0.0, ""))
    warnings: list[str] = field(default_factory=list)   # e.g. a truncated file: frames missing
    transfer: str = ""        # the stream's transfer tag (FFmpeg's color_trc name; "" untagged)

    def to_dict(self) -> dict:
        """Plain JSON types only (project files and ``panocomp info --json`` store it)."""
        return asdict(self)


# AVColorTransferCharacteristic → FFmpeg's names (2, "unspecified", and unknown codes give "")
TRANSFER_NAMES = {1: "bt709", 4: "gamma22", 5: "gamma28", 6: "smpte170m", 7: "smpte240m", 8: "linear",
                  9: "log100", 10: "log316", 11: "iec61966-2-4", 12: "bt1361e", 13: "iec61966-2-1",
                  14: "bt2020-10", 15: "bt2020-12", 16: "smpte2084", 17: "smpte428", 18: "arib-std-b67"}


@dataclass
class _Scan:
    """``VideoInfo`` plus what exact seeking needs: sorted frame pts and keyframe positions."""

    info: VideoInfo
    stream_index: int
    time_base: Fraction
    pts: np.ndarray        # (frame_count,) int64, presentation order; index i <-> pts[i]
    key_index: np.ndarray  # frame indices of keyframes (sorted)


# ---------------------------------------------------------------- errors


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _ffmpeg_reason(exc: Exception) -> str:
    import av

    if isinstance(exc, av.error.EOFError):
        return "ends before any video data (empty, unfinished or truncated recording)"
    if isinstance(exc, av.error.InvalidDataError):
        return "not a video file FFmpeg can read, or it is truncated/damaged"
    if isinstance(exc, (av.error.DecoderNotFoundError, av.error.PatchWelcomeError)):
        return f"uses a codec this build of FFmpeg cannot decode ({_one_line(exc)})"
    return f"cannot be read as a video ({_one_line(getattr(exc, 'strerror', None) or exc)})"


def _check_file(path: Path) -> None:
    try:
        st = path.stat()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as exc:
        raise InputError(f"cannot access the file ({_one_line(exc.strerror or exc)})", path) from None
    if path.is_dir():
        raise InputError("is a folder, not a video file", path)
    if st.st_size == 0:
        raise InputError("file is empty (0 bytes)", path)
    if not os.access(path, os.R_OK):
        raise InputError("cannot read the file (permission denied)", path)


def _explain_invalid(path: Path) -> str:
    """Say *why* FFmpeg refused a file where a cheap look can tell (unfinished MP4, text)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        head = b""
    if head[4:8] == b"ftyp":
        from .spherical_metadata import has_moov

        if not has_moov(path):
            return ("MP4/MOV file is truncated or unfinished: its index ('moov' box) is missing "
                    "(was the recording stopped before it was closed?)")
        return "MP4/MOV file is damaged (FFmpeg cannot parse it)"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is not None and all(c.isprintable() or c in "\r\n\t" for c in text):
        return "is a text file, not a video"
    return "not a video file FFmpeg can read (or it is damaged)"


def open_container(path: str | os.PathLike):
    """``av.open`` for reading, every failure an :class:`InputError` naming the file."""
    import av

    path = Path(path)
    _check_file(path)
    try:
        return av.open(str(path), mode="r")
    except av.error.InvalidDataError:
        raise InputError(_explain_invalid(path), path) from None
    except av.FFmpegError as exc:
        raise InputError(_ffmpeg_reason(exc), path) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({_one_line(exc.strerror or exc)})", path) from None


def video_stream(container, path: Path):
    """The main video stream (not cover art), or an :class:`InputError` saying what is there."""
    import av

    fmt = container.format.name
    if fmt.endswith("_pipe") or fmt in ("image2", "ico", "webp"):
        kind = fmt[:-5] if fmt.endswith("_pipe") else fmt
        raise InputError(f"is a still image ({kind}), not a video", path)
    if fmt in _NOT_VIDEO_FORMATS:
        raise InputError(f"is not a video file (FFmpeg reads it as '{fmt}')", path)
    streams = [s for s in container.streams.video
               if not (s.disposition & av.stream.Disposition.attached_pic)]
    if not streams:
        if container.streams.audio:
            raise InputError("has no video stream (it is audio only)", path)
        if not len(container.streams):
            raise InputError("contains no streams at all (an empty or unfinished recording?)", path)
        raise InputError("has no video stream", path)
    return streams[0]


# ---------------------------------------------------------------- projection


def discard_other_streams(container, stream) -> None:
    """Let the demuxer skip audio/data packets (less work on long files with many tracks)."""
    try:
        from av.stream import Discard

        for other in container.streams:
            if other.index != stream.index:
                other.discard = Discard.all
    except (ImportError, AttributeError, ValueError, TypeError):  # older PyAV: demux filters anyway
        pass


def guess_projection(width: int, height: int, spherical: dict | None = None) -> ProjectionGuess:
    """Equirectangular if ~2:1, top-bottom stereo if ~1:1; 360° metadata refines the message."""
    aspect = width / height if height else 0.0
    spherical = spherical or {}
    v1, v2 = spherical.get("v1", {}), spherical.get("v2", {})
    stereo = v2.get("stereo") or (v1.get("StereoMode") or "").lower() or None
    proj = v2.get("projection") or (v1.get("ProjectionType") or "").lower() or None
    meta = "with 360° metadata" if spherical else "no 360° metadata"
    shape = f"{width}×{height} (aspect {aspect:.3f})"
    if proj not in (None, "equirectangular"):
        return ProjectionGuess("unknown", aspect, f"{shape}; its 360° metadata says the projection "
                                                  f"is {proj}, which is not supported")
    if stereo == "left-right":
        return ProjectionGuess("unknown", aspect, f"{shape}; its 360° metadata says left-right "
                                                  "stereo, which is not supported")
    if _STEREO_TB_ASPECT[0] <= aspect <= _STEREO_TB_ASPECT[1]:
        why = "its 360° metadata says top-bottom stereo" if stereo == "top-bottom" else "aspect ≈ 1:1"
        return ProjectionGuess("stereo_top_bottom", aspect,
                               f"{shape}: looks like top-bottom stereo ({why}), two 2:1 eyes "
                               "stacked; use --eye top (or --eye bottom) to read one eye")
    if _EQUIRECT_ASPECT[0] <= aspect <= _EQUIRECT_ASPECT[1] and stereo in (None, "mono"):
        return ProjectionGuess("equirectangular", aspect,
                               f"{shape}: close to 2:1, equirectangular ({meta})")
    if stereo == "top-bottom":
        return ProjectionGuess("unknown", aspect, f"{shape}; its 360° metadata says top-bottom "
                                                  "stereo but the eyes would not be 2:1")
    return ProjectionGuess("unknown", aspect, f"{shape}: not 2:1, so not an equirectangular 360° video")


def check_projection(info: VideoInfo, force: bool = False) -> None:
    """Refuse (one actionable line) a video the equirectangular pipeline would silently get wrong."""
    guess = info.projection
    if force or guess.kind == "equirectangular":
        return
    shape = f"{info.width}×{info.height} (aspect {guess.aspect:.2f})"
    if guess.kind == "stereo_top_bottom":
        raise InputError(f"video is {shape} and looks like top-bottom stereo 360°; pass --eye top to "
                         "use its top half (or --force to use the whole frame anyway)", info.path)
    note = ""
    if "metadata says" in guess.message:
        note = " (" + guess.message.split("; ", 1)[-1] + ")"
    raise InputError(f"video is {shape}, not an equirectangular 2:1 video{note}; pass --force to use "
                     "it anyway", info.path)


# ---------------------------------------------------------------- probing


def _container_name(format_name: str, path: Path) -> str:
    aliases = format_name.split(",")
    ext = path.suffix.lower().lstrip(".")
    if ext == "mkv":
        ext = "matroska"
    return ext if ext in aliases else aliases[0]


def _frame_pts(frame) -> int | None:
    return frame.pts if frame.pts is not None else frame.dts


def iter_decoded(container, stream) -> Iterator:
    """Decoded frames in display order from the current position (shared by scan and reader).

    Damaged packets (a truncated file's last one) are never sent to the decoder: with frame
    threading one bad packet can swallow the frames still queued behind it, so the scan and the
    reader would disagree on which frames exist.
    """
    import av

    try:
        for packet in container.demux(stream):
            if packet.is_corrupt:
                continue
            try:
                frames = packet.decode()
            except av.FFmpegError:
                continue  # a damaged packet: its frame simply does not exist
            yield from frames
        return
    except av.FFmpegError:
        pass  # demux error = end of the readable data (truncated file) ...
    yield from _drain(stream)  # ... but the frames already queued in the decoder still count


def _drain(stream) -> list:
    """Flush the decoder (the EOF packet never came because the demuxer failed)."""
    import av

    try:
        return list(stream.codec_context.decode(None))
    except (av.FFmpegError, ValueError):
        return []


def scan_video(path: str | os.PathLike) -> _Scan:
    """Probe + the exact frame table (shared by :func:`probe_video` and :class:`VideoReader`)."""
    import av

    path = Path(path)
    container = open_container(path)
    try:
        stream = video_stream(container, path)
        stream.thread_type = "AUTO"  # decode checks below run as the reader will decode
        discard_other_streams(container, stream)
        cc = stream.codec_context
        width, height = int(cc.width or 0), int(cc.height or 0)
        if width <= 0 or height <= 0:
            raise InputError("its video stream has no frame size (damaged or unsupported)", path)
        tb = stream.time_base or Fraction(1, 90000)

        pts_list: list[int] = []
        key_pts: list[int] = []
        total_bytes = 0
        suspicious = False
        head: int | None = None  # pts of the first frame the decoder gives from the file start
        decoding = True
        try:
            # One pass: demux every packet (no decode) and, until the first frame comes out,
            # also decode -- exactly what the reader does when it restarts at frame 0.
            for pkt in container.demux(stream):
                if pkt.is_corrupt:
                    suspicious = True
                    continue
                if decoding:
                    try:
                        frames = pkt.decode()
                    except av.FFmpegError:
                        frames = []
                    got = [q for q in map(_frame_pts, frames) if q is not None]
                    if got:
                        head, decoding = min(got), False
                if pkt.size == 0 or pkt.is_discard:
                    continue  # the EOF flush packet / before an edit list's start (never shown)
                p = pkt.pts if pkt.pts is not None else pkt.dts
                if p is None:
                    raise InputError("its video packets carry no timestamps; remux it first "
                                     "(ffmpeg -i IN -c copy OUT.mp4)", path)
                pts_list.append(p)
                total_bytes += pkt.size
                if pkt.is_keyframe:
                    key_pts.append(p)
        except av.FFmpegError:
            suspicious = True  # truncated/damaged: keep what was readable
            if decoding:
                got = [q for q in map(_frame_pts, _drain(stream)) if q is not None]
                head = min(got) if got else None
        stated = int(stream.frames or 0)
        if stated and stated != len(pts_list):
            suspicious = True
        if not pts_list:
            raise InputError("has a video stream but no frames", path)
        if head is None:
            raise InputError("no frame of its video stream can be decoded (damaged, truncated "
                             "or unsupported)", path)

        pts = np.unique(np.asarray(pts_list, dtype=np.int64))
        keys = np.unique(np.asarray(key_pts, dtype=np.int64))
        pts = pts[pts >= head]
        # Tail: on a damaged file, only frames of the last GOP that really decode count.
        if suspicious and len(keys):
            last_key = int(keys[keys <= pts[-1]][-1]) if np.any(keys <= pts[-1]) else int(pts[0])
            container.seek(last_key, stream=stream, backward=True)
            decoded = np.asarray([p for p in map(_frame_pts, iter_decoded(container, stream))
                                  if p is not None], dtype=np.int64)
            tail = pts[pts >= last_key]
            bad = tail[~np.isin(tail, decoded)]
            pts = pts[~np.isin(pts, bad)]
        if len(pts) == 0:
            raise InputError("no frame of its video stream can be decoded", path)
        keys = keys[np.isin(keys, pts)]
        if len(keys) == 0 or keys[0] != pts[0]:
            keys = np.concatenate([[pts[0]], keys])  # decoding from the start always works
        key_index = np.searchsorted(pts, keys).astype(np.int64)

        fps = _frame_rate(stream, pts, tb)
        n = int(len(pts))
        duration = n / fps
        warnings = _missing_frames_warning(n, fps, stated, container, stream, tb)
        spherical = {}
        if container.format.name.startswith("mov"):
            try:
                spherical = read_spherical_metadata(path)
            except (InputError, ValueError, IndexError, struct.error):
                spherical = {}
        info = VideoInfo(
            path=os.fspath(path), width=width, height=height, fps=fps, frame_count=n,
            duration_s=duration, codec=cc.name or "unknown",
            pix_fmt=cc.pix_fmt or "unknown",
            bit_rate=int(round(total_bytes * 8 / duration)) if duration > 0 else None,
            container=_container_name(container.format.name, path),
            has_audio=bool(container.streams.audio), spherical=spherical,
            projection=guess_projection(width, height, spherical), warnings=warnings,
            transfer=TRANSFER_NAMES.get(int(cc.color_trc or 2), ""))
        return _Scan(info, stream.index, Fraction(tb), pts, key_index)
    except av.FFmpegError as exc:
        raise InputError(_ffmpeg_reason(exc), path) from None
    finally:
        container.close()


def _missing_frames_warning(n: int, fps: float, stated: int, container, stream, tb: Fraction) -> list[str]:
    """A warning when the header promises more video than can be read (a file cut short: an MP4
    with its index at the front keeps listing the lost frames)."""
    expected = stated
    if not expected:
        length = None
        if stream.duration and tb:
            length = float(stream.duration * tb)
        elif container.duration:
            length = container.duration / 1e6           # AV_TIME_BASE
        expected = int(round(length * fps)) if length and math.isfinite(length) else 0
    if expected <= n or expected - n < max(2, 0.02 * expected):
        return []
    return [f"only {n} of the {expected} frames its header lists can be read: the file is truncated "
            f"or damaged after {n / fps:.2f} s (the rest of the video is ignored; re-copy or "
            f"re-export it to use all of it)"]


def _frame_rate(stream, pts: np.ndarray, tb: Fraction) -> float:
    """The nominal rate (TUM timestamps are index / fps); measured from pts where none is stated."""
    for rate in (stream.average_rate, stream.guessed_rate, stream.base_rate):
        if rate is not None and rate > 0 and math.isfinite(float(rate)):
            measured = _measured_rate(pts, tb)
            # A header rate 2x off (field rate, 1000 fps Matroska guesses) loses to the pts.
            if measured is None or abs(float(rate) / measured - 1.0) < 0.05:
                return float(rate)
            return measured
    measured = _measured_rate(pts, tb)
    if measured is None:
        return 30.0  # one frame and no stated rate: any rate describes it
    return measured


def _measured_rate(pts: np.ndarray, tb: Fraction) -> float | None:
    if len(pts) < 2 or pts[-1] <= pts[0]:
        return None
    return float((len(pts) - 1) / (float(pts[-1] - pts[0]) * float(tb)))


def probe_video(path: str | os.PathLike) -> VideoInfo:
    """Facts about a video file; one :class:`InputError` (never a traceback) for any bad input."""
    return scan_video(path).info


def format_info(info: VideoInfo) -> str:
    """Multi-line human summary for ``panocomp info VIDEO``."""
    mins, secs = divmod(info.duration_s, 60.0)
    hours, mins = divmod(int(mins), 60)
    rate = f"{info.bit_rate / 1000:.0f} kb/s" if info.bit_rate else "unknown bit rate"
    lines = [
        f"file:        {info.path}",
        f"size:        {info.width}×{info.height}",
        f"fps:         {info.fps:.3f}",
        f"frames:      {info.frame_count}",
        f"duration:    {info.duration_s:.3f} s ({hours:d}:{mins:02d}:{secs:06.3f})",
        f"codec:       {info.codec}, {info.pix_fmt}, {rate}",
        f"transfer:    {info.transfer or 'untagged'} (camera_response auto: {auto_curve(info.transfer)})",
        f"container:   {info.container}",
        f"audio:       {'yes' if info.has_audio else 'no'}",
        f"projection:  {info.projection.kind} — {info.projection.message}",
    ]
    lines += [f"warning:     {w}" for w in info.warnings]
    if not info.spherical:
        lines.append("spherical:   none")
    else:
        for version in sorted(info.spherical):
            fields = ", ".join(f"{k}={_flat(v)}" for k, v in info.spherical[version].items())
            lines.append(f"spherical:   {version}: {fields}")
    return "\n".join(lines)


def _flat(value: object) -> str:
    if isinstance(value, dict):
        return "(" + " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                              for k, v in value.items()) + ")"
    return str(value)
