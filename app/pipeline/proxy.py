"""A small, quickly seekable copy of the project's video, for the editor's scrubbing.

Why: a random seek in a 5.7K H.264 source with a one- or two-second GOP decodes up to ~60 full
frames; the proxy (at most :data:`PROXY_WIDTH` px wide, a keyframe every :data:`PROXY_GOP`
frames, no B-frames, x264's ``fastdecode``) answers one with a few small frames. Frame ``k`` of the
proxy is frame ``k`` of the video (every frame, in display order, at the video's nominal rate), so
the viewport shows the same instant from either. It is made during ``panocomp process`` in one
decode pass at the proxy's size, into ``cache/proxy/<key>/proxy.mp4``, keyed by the video's content.
"""
from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

from panocomp.engine.errors import PanocompError
from panocomp.engine.io import write_json
from panocomp.engine.progress import Progress, report

from .stage_inputs import SCHEMA_VERSION, check_video, project_cache

PROXY_STAGE = "proxy"
PROXY_FILE = "proxy.mp4"
SOURCE_FILE = "source.json"
PROXY_WIDTH = 960        # px: a viewport's share of a 360° frame at this width is ~ screen size while scrubbing
PROXY_GOP = 8            # frames between keyframes: a seek decodes at most this many small frames
PROXY_CRF = 26
PROXY_VERSION = 1        # bump when the proxy's encoding changes


def proxy_size(width: int, height: int, max_width: int = PROXY_WIDTH) -> tuple[int, int]:
    """The proxy's (even) size for a ``width``×``height`` video: at most ``max_width`` wide, same aspect."""
    w = max(2, min(int(max_width), int(width)) // 2 * 2)
    h = max(2, int(round(w * height / width / 2.0)) * 2)
    return w, h


def proxy_key(project, width: int = PROXY_WIDTH, progress: Progress | None = None) -> str:
    params = {"version": PROXY_VERSION, "max_width": int(width), "gop": PROXY_GOP, "crf": PROXY_CRF}
    return project_cache(project).key(PROXY_STAGE, params, [check_video(project)], progress=progress)


def ensure_proxy(project, progress: Progress | None = None, width: int = PROXY_WIDTH) -> Path:
    """The proxy of the project's video (made now unless its cache entry exists); its path."""
    video = check_video(project)
    cache = project_cache(project)
    key = proxy_key(project, width)
    hit = cache.lookup(PROXY_STAGE, key)
    if hit is None:
        with cache.write(PROXY_STAGE, key) as tmp:
            write_proxy(video, tmp / PROXY_FILE, width, progress)
            write_json(tmp / SOURCE_FILE, {"schema_version": SCHEMA_VERSION, "video": str(video),
                                           "fingerprint": cache.fingerprint(video)})
        hit = cache.lookup(PROXY_STAGE, key)
    return hit / PROXY_FILE


def proxy_path(project, width: int = PROXY_WIDTH) -> Path | None:
    """The proxy of the project's video as it is now, or None (not made yet, or the video is
    missing). Any proxy entry made from a video of the same content serves."""
    try:
        video = check_video(project)
        cache = project_cache(project)
        hit = cache.lookup(PROXY_STAGE, proxy_key(project, width))
        if hit is not None:
            return hit / PROXY_FILE
        current = cache.fingerprint(video)
    except (PanocompError, OSError):     # the video is missing or unreadable: no proxy to show
        return None
    for _, entry in cache.entries(PROXY_STAGE):
        try:
            if json.loads((entry / SOURCE_FILE).read_text("utf-8")).get("fingerprint") == current:
                return entry / PROXY_FILE
        except (OSError, ValueError, AttributeError):
            continue
    return None


def write_proxy(video: Path, out: Path, max_width: int = PROXY_WIDTH,
                progress: Progress | None = None) -> int:
    """Encode every frame of ``video`` at :func:`proxy_size` into ``out`` (H.264, short GOP);
    returns the frame count. Decodes through swscale at the small size (area filter)."""
    import av

    from panocomp.engine.video import VideoReader

    with VideoReader(video) as probe:
        size = proxy_size(probe.width, probe.height, max_width)
    reader = VideoReader(video, size=size)
    n = reader.frame_count
    container = av.open(str(out), mode="w", format="mp4")
    try:
        rate = Fraction(reader.fps).limit_denominator(1001)
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        cc = stream.codec_context
        cc.time_base = 1 / rate
        cc.colorspace, cc.color_primaries, cc.color_trc, cc.color_range = 1, 1, 1, 1   # BT.709 limited
        cc.options = {"crf": str(PROXY_CRF), "preset": "veryfast", "tune": "fastdecode",
                      "x264-params": f"keyint={PROXY_GOP}:min-keyint={PROXY_GOP}:scenecut=0:bframes=0"}
        report(progress, 0, n, "proxy")
        for i, rgb in reader.frames():
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
            yuv = frame.reformat(format="yuv420p", dst_colorspace="ITU709", dst_color_range="MPEG")
            yuv.pts, yuv.time_base = i, cc.time_base
            for packet in stream.encode(yuv):
                container.mux(packet)
            report(progress, i + 1, n, "proxy")
        for packet in stream.encode(None):
            container.mux(packet)
    finally:
        container.close()
        reader.close()
    return n
