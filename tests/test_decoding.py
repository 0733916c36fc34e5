"""The background decode the tracker follows: same frames, errors and cancels reach the consumer."""
from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest

from panocomp.engine.errors import Cancelled, InputError
from panocomp.engine.progress import Progress
from panocomp.engine.video import VideoReader
from panocomp.sfm.decoding import DecodingFrames


def test_frames_match_sequential_decoding(mp4):
    with VideoReader(mp4, size=(64, 32)) as r:
        want = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for _, f in r.frames(3, 20)]
    with DecodingFrames(mp4, (64, 32), start=3, stop=20) as frames:
        assert frames.shape == (17, 32, 64) and frames.dtype == np.uint8
        got = [frames[i].copy() for i in range(len(frames))]   # waits frame by frame
        frames.wait()
        assert frames.small.shape == (17, 8, 16, 3)
        assert not frames.is_blank()
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    assert not any(t.name == "panocomp-decode" for t in threading.enumerate())


def test_decode_error_is_raised_in_the_consumer(mp4, monkeypatch):
    def broken(self, start=0, stop=None, step=1):
        for i in range(start, start + 5):
            yield i, np.zeros((32, 64, 3), np.uint8)
        raise InputError("frame 5 cannot be decoded (the video is damaged)", mp4)

    monkeypatch.setattr(VideoReader, "frames", broken)
    with DecodingFrames(mp4, (64, 32)) as frames:
        assert frames[4].shape == (32, 64)
        with pytest.raises(InputError, match="damaged"):
            frames[10]
        with pytest.raises(InputError, match="damaged"):
            frames.wait()


def test_cancel_stops_the_decoder(mp4, monkeypatch):
    gate = threading.Event()

    def slow(self, start=0, stop=None, step=1):
        for i in range(start, stop):
            gate.wait(5)
            yield i, np.zeros((32, 64, 3), np.uint8)

    monkeypatch.setattr(VideoReader, "frames", slow)
    progress = Progress()
    before = set(threading.enumerate())
    frames = DecodingFrames(mp4, (64, 32), progress=progress)
    decoder = [t for t in threading.enumerate() if t not in before and t.name == "panocomp-decode"]
    assert len(decoder) == 1
    progress.cancel()
    with pytest.raises(Cancelled):
        frames[20]          # waiting for a frame notices the cancel
    gate.set()
    decoder[0].join(5)      # and the decoder stops by itself, without close()
    assert not decoder[0].is_alive()
    frames.close()


def test_empty_range_is_an_input_error(mp4):
    with pytest.raises(InputError, match="no frames"):
        DecodingFrames(mp4, (64, 32), start=40)
