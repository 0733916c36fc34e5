"""The editor's scrubbing proxy (app.pipeline.proxy): every frame of the video in order, small, a
keyframe every few frames; cached by the video's content; a cancel leaves nothing behind."""
import shutil

import numpy as np
import pytest

from panocomp.app.pipeline.proxy import PROXY_GOP, PROXY_STAGE, ensure_proxy, proxy_path, proxy_size
from panocomp.engine.errors import Cancelled, InputError
from panocomp.engine.progress import Progress
from panocomp.engine.project import create_project
from panocomp.engine.video import VideoReader
from panocomp.engine.video.probe import scan_video

from synthetic_inputs import index_of

WIDTH = 64      # the 128×64 test clip's proxy: half its width, so the bars still read


@pytest.fixture
def project(mp4, tmp_path):
    video = tmp_path / "clip.mp4"
    shutil.copy(mp4, video)
    return create_project(tmp_path / "proj", video)


def test_proxy_sizes_keep_the_aspect_and_are_even():
    assert proxy_size(5760, 2880) == (960, 480)
    assert proxy_size(1000, 500, 333) == (332, 166)
    assert proxy_size(128, 64) == (128, 64)          # never larger than the video
    w, h = proxy_size(3840, 1920, 961)
    assert w % 2 == 0 and h % 2 == 0 and w <= 961


def test_the_proxy_holds_every_frame_in_order_with_short_gops(project, mp4):
    assert proxy_path(project, WIDTH) is None
    path = ensure_proxy(project, width=WIDTH)
    assert path.is_file() and path.parent.parent.name == PROXY_STAGE
    assert proxy_path(project, WIDTH) == path
    scan = scan_video(path)
    with VideoReader(mp4) as src, VideoReader(path) as px:
        assert (px.width, px.height) == (WIDTH, WIDTH // 2) and px.frame_count == src.frame_count
        assert [index_of(f) for _, f in px.frames()] == list(range(src.frame_count))
        assert px.fps == pytest.approx(src.fps)
        small = VideoReader(mp4, size=(px.width, px.height))
        err = np.abs(px.read(17).astype(int) - small.read(17).astype(int))
        small.close()
        assert np.mean(err) < 6.0                   # the same picture, re-encoded
    assert np.max(np.diff(scan.key_index)) <= PROXY_GOP and scan.key_index[0] == 0
    mtime = path.stat().st_mtime_ns
    assert ensure_proxy(project, width=WIDTH) == path and path.stat().st_mtime_ns == mtime   # cached


def test_a_changed_video_has_no_proxy_and_a_missing_one_says_so(project, tmp_path):
    ensure_proxy(project, width=WIDTH)
    from panocomp.engine.video import VideoWriter

    with VideoWriter(project.video_path, 128, 64, 30) as w:     # other content, same path
        for i in range(5):
            w.write(np.full((64, 128, 3), 40 * i, np.uint8))
    assert proxy_path(project, WIDTH) is None
    project.video_path.unlink()
    assert proxy_path(project, WIDTH) is None
    with pytest.raises(InputError, match="video is missing"):
        ensure_proxy(project, width=WIDTH)


def test_a_cancelled_proxy_leaves_no_entry_and_the_next_run_completes(project):
    calls = []

    def listener(stage, done, total, text):
        calls.append(done)
        if done >= 5:
            progress.cancel()

    progress = Progress(listener)
    with pytest.raises(Cancelled):
        ensure_proxy(project, progress.sub("proxy"), width=WIDTH)
    stage_dir = project.cache_dir / PROXY_STAGE
    assert 5 <= max(calls) < 40 and list(stage_dir.iterdir()) == []      # no entry, no temp folder
    assert proxy_path(project, WIDTH) is None
    assert ensure_proxy(project, width=WIDTH).is_file()
