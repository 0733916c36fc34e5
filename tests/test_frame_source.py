"""The editor's playback frames (app.pipeline.frame_source): exactly VideoReader's frames, decoded
ahead of the play head, the proxy's while scrubbing and the full frame once the scrub rests, an LRU
bounded in megabytes, a thread that close() joins."""
import queue
import time

import numpy as np
import pytest

from panocomp.app.pipeline.frame_source import FrameSource
from panocomp.app.pipeline.proxy import write_proxy
from panocomp.engine.video import VideoReader

from synthetic_inputs import index_of

TIMEOUT = 20.0


@pytest.fixture(scope="module")
def proxy(mp4, tmp_path_factory):
    path = tmp_path_factory.mktemp("proxy") / "proxy.mp4"
    write_proxy(mp4, path, max_width=64)
    return path


def delivered():
    """An on_frame callback and the queue it fills."""
    q = queue.Queue()
    return q, lambda k, arr, is_proxy: q.put((k, arr, is_proxy))


def until(condition, timeout=TIMEOUT):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def test_frames_are_exactly_the_readers_in_any_order(mp4):
    q, on_frame = delivered()
    with VideoReader(mp4) as reader, FrameSource(mp4, on_frame=on_frame, cache_frames=0) as src:
        assert src.wait_ready(TIMEOUT) and src.frame_count == reader.frame_count
        for k in (17, 3, 39, 4, 0):
            hit = src.request(k)
            got = hit if hit is not None else q.get(timeout=TIMEOUT)
            assert got[0] == k and not got[2]
            assert np.array_equal(got[1], reader.read(k)) and not got[1].flags.writeable
            assert src.get(k)[0] == k
        assert src.request(99)[0] == 39 or q.get(timeout=TIMEOUT)[0] == 39    # clamped to the last frame


def test_playing_reads_ahead_so_the_next_frames_are_in_memory(mp4):
    q, on_frame = delivered()
    with FrameSource(mp4, on_frame=on_frame, cache_frames=12) as src:
        src.request(5)
        assert q.get(timeout=TIMEOUT)[0] == 5
        until(lambda: set(range(6, 18)) <= set(src.cached_frames()))
        assert src.cached_frames() == list(range(5, 18))      # no further than cache_frames ahead
        assert src.decoded["full"] == 13                     # each frame decoded once
        for k in range(6, 18):                               # playing: every frame answered at once
            hit = src.request(k)
            assert hit is not None and hit[0] == k and not hit[2] and index_of(hit[1]) == k
        until(lambda: 29 in src.cached_frames())             # and it keeps ahead of the play head
    assert q.empty()                                         # nothing delivered twice


def test_a_scrub_is_answered_by_the_proxy_then_by_the_full_frame(mp4, proxy):
    q, on_frame = delivered()
    with VideoReader(mp4) as reader, FrameSource(mp4, proxy, on_frame=on_frame, settle_s=1.0) as src:
        assert src.wait_ready(TIMEOUT) and src.proxy_size == (64, 32)
        src.request(22, scrubbing=True)
        k, arr, is_proxy = q.get(timeout=TIMEOUT)
        assert (k, is_proxy, arr.shape) == (22, True, (32, 64, 3)) and index_of(arr) == 22
        t_proxy = time.monotonic()
        k, arr, is_proxy = q.get(timeout=TIMEOUT)            # the scrub rested: the full frame
        assert (k, is_proxy) == (22, False) and np.array_equal(arr, reader.read(22))
        assert time.monotonic() - t_proxy > 0.5
        assert src.get(22)[2] is False and src.decoded["full"] == 1
        # a scrub that moves on: the positions it passed are dropped, never decoded in full
        for k in range(30, 36):
            src.request(k, scrubbing=True)
        answers = [q.get(timeout=TIMEOUT)]
        while answers[-1][0] != 35:
            answers.append(q.get(timeout=TIMEOUT))
        frames = [a[0] for a in answers]
        assert all(a[2] for a in answers) and frames == sorted(set(frames))
        assert index_of(answers[-1][1]) == 35 and src.decoded["full"] == 1
        assert src.request(35, scrubbing=True)[2]           # its proxy frame, cached: at once
        hit = src.request(35)                               # the scrub ends: the full frame now
        k, arr, is_proxy = hit if hit is not None and not hit[2] else q.get(timeout=TIMEOUT)
        assert (k, is_proxy) == (35, False) and np.array_equal(arr, reader.read(35))


def test_the_cache_is_bounded_in_megabytes_and_close_joins_the_thread(mp4):
    frame_mb = 128 * 64 * 3 / 1e6
    src = FrameSource(mp4, cache_frames=30, cache_mb=6 * frame_mb)
    src.request(0)
    until(lambda: len(src.cached_frames()) >= 5)
    time.sleep(0.2)
    assert src.cached_mb <= 6 * frame_mb + 1e-9 and len(src.cached_frames()) <= 6
    for k in range(1, 20):
        src.request(k)
        time.sleep(0.005)
    until(lambda: 19 in src.cached_frames())
    assert src.cached_mb <= 6 * frame_mb + 1e-9 and src.get(0) is None    # the oldest went first
    src.close()
    assert not src._thread.is_alive()


def test_a_missing_video_reports_an_error_and_no_frames(tmp_path):
    errors = []
    src = FrameSource(tmp_path / "gone.mp4", on_error=errors.append)
    assert not src.wait_ready(TIMEOUT) and src.error and "gone.mp4" in src.error
    assert src.request(3) is None and src.get(3) is None and errors == [src.error]
    src.close()
