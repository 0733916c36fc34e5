"""Frames for the editor's playback and scrubbing, decoded on a background thread (Qt-free).

Why a thread that reads ahead: decoding forward is far cheaper than seeking (a seek decodes from
the keyframe before the frame; one decode of the next frame is all that playing needs), so while
the video plays the thread keeps ``cache_frames`` frames decoded ahead of the play head and each
request is answered from memory. While the user scrubs, a request is answered first from the proxy
(app.pipeline.proxy: small, a keyframe every few frames, so a random frame costs a few ms), and once
the play head has rested ``settle_s`` — or at once for a request that is not a scrub — by the
full frame. Only the latest request counts: a scrub that moves on drops the frames it passed.

Frames live in an LRU cache bounded in megabytes; the arrays handed out are read-only views of it.
``on_frame(frame_index, ndarray, is_proxy)`` is called on the decode thread whenever the frame of
the current request becomes available in a better form than :meth:`FrameSource.request` returned
(it must be quick and thread-safe: the editor queues it to the UI thread).
"""
from __future__ import annotations

import collections
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from panocomp.engine.errors import PanocompError

Frame = tuple[int, np.ndarray, bool]          # (frame index, (H, W, 3) uint8 RGB, is_proxy)
CACHE_FRAMES = 24          # frames decoded ahead of the play head
CACHE_MB = 768.0           # LRU bound: about 64 frames at 2880×1440
SETTLE_S = 0.15            # a scrub resting this long gets its full frame


class FrameSource:
    """Decode-ahead frames of ``video_path`` (at ``size``, default the video's own), with
    ``proxy_path`` (same frames, smaller) for scrubbing. The readers are opened on the thread,
    so construction never blocks; :meth:`wait_ready` waits for them (``error`` says what failed)."""

    def __init__(self, video_path: str | Path, proxy_path: str | Path | None = None,
                 cache_frames: int = CACHE_FRAMES, cache_mb: float = CACHE_MB,
                 size: tuple[int, int] | None = None,
                 on_frame: Callable[[int, np.ndarray, bool], None] | None = None,
                 on_error: Callable[[str], None] | None = None, settle_s: float = SETTLE_S):
        self.video_path = Path(video_path)
        self.proxy_path = None if proxy_path is None else Path(proxy_path)
        self._ahead_max = max(0, int(cache_frames))
        self._cap = int(cache_mb * 1e6)
        self._size = size
        self._on_frame, self._on_error = on_frame, on_error
        self._settle = float(settle_s)
        self._cond = threading.Condition()
        self._cache: collections.OrderedDict[tuple[int, bool], np.ndarray] = collections.OrderedDict()
        self._bytes = 0
        self._req: tuple[int, bool, float] | None = None    # (frame, scrubbing, when)
        self._have: str | None = None                       # None, "proxy" or "full" for the request
        self._bad: set[int] = set()
        self._closed = False
        self._ready = threading.Event()
        self.error: str | None = None
        self.frame_count = 0
        self.fps = 0.0
        self.frame_size: tuple[int, int] | None = None      # (w, h) of full frames
        self.proxy_size: tuple[int, int] | None = None
        self.decoded = {"full": 0, "proxy": 0}              # frames decoded so far (for measuring)
        self._full = self._proxy = None
        self._thread = threading.Thread(target=self._run, name="frame-source", daemon=True)
        self._thread.start()

    # -- the UI thread's side

    def wait_ready(self, timeout: float | None = None) -> bool:
        """Whether the readers are open (False: not yet, or ``error`` is set)."""
        return self._ready.wait(timeout) and self.error is None

    def request(self, frame: int, scrubbing: bool = False) -> Frame | None:
        """Make ``frame`` the play head. Returns it at once when it is cached (the full frame, or
        while scrubbing the proxy's); else, and for a better one later, ``on_frame`` is called."""
        with self._cond:
            k = int(frame)
            if self.frame_count:
                k = min(max(k, 0), self.frame_count - 1)
            self._req = (k, bool(scrubbing), time.monotonic())
            hit = self._lookup(k, bool(scrubbing))
            self._have = None if hit is None else ("proxy" if hit[2] else "full")
            self._cond.notify_all()
            return hit

    def get(self, frame: int) -> Frame | None:
        """The cached full frame, else the cached proxy frame, else None."""
        with self._cond:
            return self._lookup(int(frame), True)

    def cached_frames(self, proxy: bool = False) -> list[int]:
        with self._cond:
            return sorted(k for k, p in self._cache if p == proxy)

    @property
    def cached_mb(self) -> float:
        return self._bytes / 1e6

    def close(self) -> None:
        """Stop the thread (after the frame it is decoding) and release the readers."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join()

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- cache (callers hold the lock)

    def _lookup(self, k: int, proxy_ok: bool) -> Frame | None:
        for is_proxy in ((False, True) if proxy_ok else (False,)):
            arr = self._cache.get((k, is_proxy))
            if arr is not None:
                self._cache.move_to_end((k, is_proxy))
                return k, arr, is_proxy
        return None

    def _insert(self, k: int, is_proxy: bool, arr: np.ndarray) -> None:
        key = (k, is_proxy)
        if key in self._cache:
            return
        arr.flags.writeable = False
        self._cache[key] = arr
        self._bytes += arr.nbytes
        keep = None if self._req is None else self._req[0]
        for old in list(self._cache):
            if self._bytes <= self._cap or len(self._cache) <= 1:
                break
            if old[0] == keep or old == key:
                continue
            self._bytes -= self._cache.pop(old).nbytes

    def _ahead(self) -> int:
        """Frames to read ahead: ``cache_frames``, fewer when the memory bound holds fewer."""
        if self.frame_size is None:
            return 0
        per = self.frame_size[0] * self.frame_size[1] * 3
        return max(0, min(self._ahead_max, self._cap // per - 2))

    def _next_job(self) -> tuple[tuple[int, bool] | None, float | None]:
        """What to decode next ((frame, from_proxy) or None) and, if nothing, how long to wait."""
        if self._req is None:
            return None, None
        k, scrubbing, when = self._req
        if k in self._bad:
            return None, None
        if self._have is None:
            return (k, scrubbing and self._proxy is not None), None
        if self._have == "proxy":
            rest = when + self._settle - time.monotonic()
            return ((k, False), None) if rest <= 0 else (None, rest)
        if scrubbing:
            return None, None
        for j in range(k + 1, min(k + 1 + self._ahead(), self.frame_count)):
            if (j, False) not in self._cache and j not in self._bad:
                return (j, False), None
        return None, None

    # -- the decode thread

    def _open(self) -> None:
        from panocomp.engine.video import VideoReader

        self._full = VideoReader(self.video_path, size=self._size)
        self.frame_count, self.fps = self._full.frame_count, self._full.fps
        self.frame_size = (self._full.width, self._full.height)
        if self.proxy_path is not None:
            try:
                proxy = VideoReader(self.proxy_path)
            except (PanocompError, OSError):
                proxy = None            # no proxy: scrubbing decodes full frames
            if proxy is not None and proxy.frame_count != self.frame_count:
                proxy.close()           # not this video's proxy
                proxy = None
            if proxy is not None:
                self._proxy, self.proxy_size = proxy, (proxy.width, proxy.height)

    def _run(self) -> None:
        try:
            self._open()
        except (PanocompError, OSError, ValueError) as exc:
            self.error = str(exc)
            self._ready.set()
            self._report_error(self.error)
            return
        self._ready.set()
        try:
            self._loop()
        finally:
            for reader in (self._full, self._proxy):
                if reader is not None:
                    reader.close()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while True:
                    if self._closed:
                        return
                    if self._req is not None and not 0 <= self._req[0] < self.frame_count:
                        self._req = (min(max(self._req[0], 0), self.frame_count - 1), *self._req[1:])
                    job, wait = self._next_job()
                    if job is not None:
                        break
                    self._cond.wait(wait)
            k, from_proxy = job
            try:
                arr = (self._proxy if from_proxy else self._full).read(k)
            except (PanocompError, IndexError) as exc:
                with self._cond:
                    self._bad.add(k)
                self._report_error(str(exc))
                continue
            self.decoded["proxy" if from_proxy else "full"] += 1
            with self._cond:
                self._insert(k, from_proxy, arr)
                deliver = (self._req is not None and self._req[0] == k
                           and (self._have is None or (self._have == "proxy" and not from_proxy)))
                if deliver:
                    self._have = "proxy" if from_proxy else "full"
            if deliver and self._on_frame is not None:
                try:
                    self._on_frame(k, arr, from_proxy)
                except Exception as exc:    # the consumer's bug must not stop playback
                    self._report_error(f"on_frame: {type(exc).__name__}: {exc}")

    def _report_error(self, message: str) -> None:
        if self._on_error is not None:
            try:
                self._on_error(message)
            except Exception:
                pass
