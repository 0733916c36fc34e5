"""engine.video: probing, frame-exact reading, reduced-size decoding, atomic writing, bad inputs."""
from __future__ import annotations

import json
import shutil
import struct
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from panocomp.engine.errors import InputError
from panocomp.engine.video import (ProjectionGuess, VideoInfo, VideoReader, VideoWriter, check_projection,
                          format_info, probe_video)
from panocomp.engine.video.probe import scan_video

from synthetic_inputs import index_of, pattern

ALCATRAZ = Path("/work/shared/assets/video/alcatraz_walk_ricoh_640x322.mp4")


# ---------------------------------------------------------------- synthetic videos


def make_video(path: Path, n: int = 30, w: int = 128, h: int = 64, codec: str = "libx264",
               fmt: str | None = None, start: int = 0, gop: int = 10, fps: int = 30,
               audio: bool = False, container_options: dict | None = None) -> Path:
    """A video written with PyAV directly (any container/codec/start pts, B-frames on)."""
    c = av.open(str(path), "w", format=fmt, options=container_options or {})
    s = c.add_stream(codec, rate=fps)
    s.width, s.height, s.pix_fmt = w, h, "yuv420p"
    if codec == "libx264":
        s.codec_context.options = {"g": str(gop), "preset": "fast", "bf": "3", "crf": "20"}
    elif codec == "libvpx-vp9":
        s.codec_context.options = {"g": str(gop), "deadline": "realtime", "cpu-used": "8",
                                   "crf": "30", "b": "0"}
    s.codec_context.time_base = Fraction(1, fps)
    a = None
    if audio:
        a = c.add_stream("aac" if path.suffix in (".mp4", ".mov") else "libopus"
                         if path.suffix == ".webm" else "mp2", rate=48000)
    for i in range(n):
        f = av.VideoFrame.from_ndarray(pattern(i, w, h), format="rgb24")
        f.pts = i + start
        f.time_base = Fraction(1, fps)
        for p in s.encode(f):
            c.mux(p)
    for p in s.encode(None):
        c.mux(p)
    if a is not None:
        fmt_a = a.codec_context.format.name
        spf = a.codec_context.frame_size or 1024
        for k in range(int(n / fps * 48000) // spf):
            af = av.AudioFrame(format=fmt_a, layout="stereo", samples=spf)
            for plane in af.planes:
                plane.update(bytes(plane.buffer_size))
            af.sample_rate = 48000
            af.pts = k * spf
            for p in a.encode(af):
                c.mux(p)
        for p in a.encode(None):
            c.mux(p)
    c.close()
    return path


def sequential(path: Path, **kw) -> list[np.ndarray]:
    with VideoReader(path, **kw) as r:
        return [f for _, f in r.frames()]


FORMATS = [("mp4", "libx264", None), ("mov", "libx264", None), ("mkv", "libx264", None),
           ("webm", "libvpx-vp9", None)]


# ---------------------------------------------------------------- probing


@pytest.mark.parametrize("ext,codec,fmt", FORMATS)
def test_probe_counts_fps_duration(tmp_path, ext, codec, fmt):
    path = make_video(tmp_path / f"v.{ext}", n=23, codec=codec, fmt=fmt)
    info = probe_video(path)
    assert (info.width, info.height) == (128, 64)
    assert info.frame_count == 23
    assert info.fps == pytest.approx(30.0, abs=0.01)
    assert info.duration_s == pytest.approx(23 / 30, abs=1e-6)
    assert info.codec == ("h264" if codec == "libx264" else "vp9")
    assert info.container == {"mp4": "mp4", "mov": "mov", "mkv": "matroska", "webm": "webm"}[ext]
    assert info.pix_fmt == "yuv420p"
    assert info.has_audio is False
    assert info.projection.kind == "equirectangular"
    assert info.bit_rate and info.bit_rate > 0


@pytest.mark.parametrize("ext", ["mp4", "mkv", "webm"])
def test_probe_with_audio(tmp_path, ext):
    path = make_video(tmp_path / f"a.{ext}", n=15, audio=True,
                      codec="libvpx-vp9" if ext == "webm" else "libx264")
    info = probe_video(path)
    assert info.has_audio and info.frame_count == 15


def test_writer_output_probe_and_json(mp4):
    info = probe_video(mp4)
    assert info.frame_count == 40 and info.fps == pytest.approx(30.0)
    d = info.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["projection"]["kind"] == "equirectangular"
    text = format_info(info)
    for needle in ("128×64", "30.000", "40", "h264", "yuv420p", "mp4", "equirectangular",
                   "audio:       no", "spherical:   v1", "spherical:   v2",
                   "transfer:    bt709 (camera_response auto: srgb)"):     # the writer tags BT.709
        assert needle in text, needle
    assert info.transfer == "bt709"


# ---------------------------------------------------------------- exact seeking


@pytest.mark.parametrize("ext,codec,fmt", FORMATS)
def test_read_equals_sequential(tmp_path, ext, codec, fmt):
    n = 31
    path = make_video(tmp_path / f"s.{ext}", n=n, codec=codec, fmt=fmt, gop=8)
    seq = sequential(path)
    assert len(seq) == n
    assert [index_of(f) for f in seq] == list(range(n))
    with VideoReader(path) as r:
        # keyframes (0, 8, 16), non-keyframes, last, backwards and repeated access
        for k in [0, 30, 7, 8, 9, 15, 16, 3, 3, 4, 29, 1, -1, 12]:
            got = r.read(k)
            assert got.shape == (64, 128, 3) and got.dtype == np.uint8
            assert np.array_equal(got, seq[k]), k


@pytest.mark.parametrize("ext", ["mkv", "mp4"])
def test_first_pts_not_zero(tmp_path, ext):
    path = make_video(tmp_path / f"o.{ext}", n=20, start=17, gop=6)
    info = probe_video(path)
    assert info.frame_count == 20
    seq = sequential(path)
    assert [index_of(f) for f in seq] == list(range(20))
    assert scan_video(path).pts[0] > 0  # the container really starts late
    with VideoReader(path) as r:
        for k in [0, 19, 5, 6, 7, 13, 2]:
            assert np.array_equal(r.read(k), seq[k]), k


def test_edit_list_skipping_frames(tmp_path):
    """An MP4 edit list that starts 5 frames in (a stream-copied cut): those frames do not exist."""
    from panocomp.engine.video.spherical_metadata import read_moov

    src = make_video(tmp_path / "e.mp4", n=30, gop=8)
    parsed = read_moov(src)
    elst = parsed.tree.first(b"trak").first(b"edts").first(b"elst")
    assert elst.payload[0] == 0 and struct.unpack_from(">I", elst.payload, 4)[0] == 1
    media_time = struct.unpack_from(">i", elst.payload, 12)[0]
    p = bytearray(elst.payload)
    struct.pack_into(">i", p, 12, media_time + 5 * 512)  # 512 ticks per frame at 1/15360
    elst.payload = bytes(p)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(src.read_bytes()[:parsed.moov.offset] + parsed.tree.to_bytes())
    assert probe_video(cut).frame_count == 25
    seq = sequential(cut)
    assert [index_of(f) for f in seq] == list(range(5, 30))
    with VideoReader(cut) as r:
        for k in [0, 24, 3, 4, 11, 1]:
            assert np.array_equal(r.read(k), seq[k]), k


def test_variable_frame_rate(tmp_path):
    """Irregular timestamps (a phone's VFR): index is the display position, not time × fps."""
    times = [0, 1, 2, 4, 5, 6, 9, 10, 11, 12, 15, 16, 18, 19, 20, 23]
    path = tmp_path / "vfr.mkv"
    c = av.open(str(path), "w")
    s = c.add_stream("libx264", rate=30)
    s.width, s.height, s.pix_fmt = 128, 64, "yuv420p"
    s.codec_context.options = {"g": "5", "preset": "fast"}
    s.codec_context.time_base = Fraction(1, 30)
    for i, t in enumerate(times):
        f = av.VideoFrame.from_ndarray(pattern(i), format="rgb24")
        f.pts, f.time_base = t, Fraction(1, 30)
        for p in s.encode(f):
            c.mux(p)
    for p in s.encode(None):
        c.mux(p)
    c.close()
    info = probe_video(path)
    assert info.frame_count == len(times)
    seq = sequential(path)
    assert [index_of(f) for f in seq] == list(range(len(times)))
    with VideoReader(path) as r:
        for k in [15, 0, 7, 6, 12, 3]:
            assert np.array_equal(r.read(k), seq[k]), k


def test_real_bframes_present(mp4):
    """The seek tests mean something only if decode order differs from display order."""
    c = av.open(str(mp4))
    pts = [p.pts for p in c.demux(c.streams.video[0]) if p.size]
    c.close()
    assert pts != sorted(pts)


def test_frames_range_step_and_interleaving(mp4):
    seq = sequential(mp4)
    with VideoReader(mp4) as r:
        got = list(r.frames(3, 29, 4))
        assert [i for i, _ in got] == list(range(3, 29, 4))
        for i, f in got:
            assert np.array_equal(f, seq[i])
        # a frames() iterator and read() do not disturb each other
        it = r.frames(10)
        i0, f0 = next(it)
        assert np.array_equal(r.read(35), seq[35])
        i1, f1 = next(it)
        assert (i0, i1) == (10, 11) and np.array_equal(f1, seq[11])
        assert list(r.frames(50)) == []
        assert [i for i, _ in r.frames(38, 1000)] == [38, 39]


def test_chunks_cover_all_frames_once(mp4):
    seq = sequential(mp4)
    with VideoReader(mp4) as r:
        seen = []
        for first, block in r.chunks(7):
            assert block.dtype == np.uint8 and block.shape[1:] == (64, 128, 3)
            assert 1 <= len(block) <= 7
            for k, f in enumerate(block):
                seen.append(first + k)
                assert np.array_equal(f, seq[first + k])
        assert seen == list(range(40))
        blocks = list(r.chunks(4, start=5, stop=30, step=3))
        assert [b.shape[0] for _, b in blocks] == [4, 4, 1]
        assert [first for first, _ in blocks] == [5, 17, 29]
        assert np.array_equal(blocks[0][1][1], seq[8])


def test_reduced_size(mp4):
    full = sequential(mp4)
    with VideoReader(mp4, size=(64, 32)) as r:
        assert (r.width, r.height, r.frame_count) == (64, 32, 40)
        f = r.read(13)
        assert f.shape == (32, 64, 3) and f.dtype == np.uint8
        assert index_of(f) == 13
        ref = cv2.resize(full[13], (64, 32), interpolation=cv2.INTER_AREA)
        assert np.abs(f.astype(int) - ref.astype(int)).mean() < 4.0
        assert np.array_equal(f, dict(r.frames(13, 14))[13])
    with VideoReader(mp4, size=(256, 128)) as r:  # upscaling works too
        assert r.read(0).shape == (128, 256, 3)


def test_stereo_eye(tmp_path):
    path = tmp_path / "tb.mp4"
    with VideoWriter(path, 128, 128, 30, stereo="top-bottom", preset="fast") as w:
        for i in range(6):
            w.write(np.concatenate([pattern(i), 255 - pattern(i)], axis=0))
    info = probe_video(path)
    assert info.projection.kind == "stereo_top_bottom"
    full = sequential(path)
    top = sequential(path, eye="top")
    bottom = sequential(path, eye="bottom")
    assert top[0].shape == (64, 128, 3) and bottom[0].shape == (64, 128, 3)
    assert np.array_equal(top[4], full[4][:64]) and np.array_equal(bottom[4], full[4][64:])
    with VideoReader(path, size=(64, 32), eye="top") as r:
        assert (r.width, r.height) == (64, 32)
        f = r.read(5)
        assert f.shape == (32, 64, 3) and index_of(f) == 5
    with pytest.raises(ValueError):
        VideoReader(path, eye="left")


def test_reader_misuse(mp4):
    r = VideoReader(mp4)
    with pytest.raises(IndexError):
        r.read(40)
    with pytest.raises(IndexError):
        r.read(-41)
    with pytest.raises(ValueError):
        r.frames(step=0)
    with pytest.raises(ValueError):
        r.chunks(0)
    it = r.frames()
    next(it)
    r.close()
    with pytest.raises(StopIteration):
        next(it)  # close() also closed the unfinished iterator
    with pytest.raises(ValueError):
        r.read(0)


# ---------------------------------------------------------------- writer


def test_writer_roundtrip_colours(tmp_path):
    path = tmp_path / "c.mp4"
    colours = [(200, 30, 60), (20, 180, 240), (128, 128, 128), (250, 250, 10)]
    with VideoWriter(path, 64, 32, 25, crf=10) as w:
        for c in colours:
            w.write(np.full((32, 64, 3), c, np.uint8))
    info = probe_video(path)
    assert info.fps == pytest.approx(25.0) and info.frame_count == 4
    for c, f in zip(colours, sequential(path)):
        assert np.abs(f.reshape(-1, 3).mean(0) - np.array(c)).max() < 3.0, c


def test_writer_atomic_on_exception(tmp_path):
    target = tmp_path / "out.mp4"
    with pytest.raises(RuntimeError):
        with VideoWriter(target, 64, 32, 30) as w:
            w.write(pattern(0, 64, 32))
            assert list(tmp_path.iterdir()) != []  # the hidden temp file exists meanwhile
            assert not target.exists()
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_writer_abort_and_forgotten_writer(tmp_path):
    w = VideoWriter(tmp_path / "a.mp4", 64, 32, 30)
    w.write(pattern(1, 64, 32))
    w.abort()
    w2 = VideoWriter(tmp_path / "b.mp4", 64, 32, 30)
    w2.write(pattern(1, 64, 32))
    del w2  # never closed: dropped like a cancelled render
    import gc

    gc.collect()
    assert list(tmp_path.iterdir()) == []


def test_writer_keeps_old_target_on_failure(tmp_path, mp4):
    target = tmp_path / "out.mp4"
    shutil.copy(mp4, target)
    before = target.read_bytes()
    with pytest.raises(ValueError):
        with VideoWriter(target, 64, 32, 30) as w:
            w.write(np.zeros((32, 66, 3), np.uint8))  # wrong shape
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mp4"]


def test_writer_argument_errors(tmp_path):
    with pytest.raises(ValueError, match="even"):
        VideoWriter(tmp_path / "a.mp4", 65, 32, 30)
    with pytest.raises(ValueError, match="even"):
        VideoWriter(tmp_path / "a.mp4", 64, 33, 30)
    with pytest.raises(ValueError):
        VideoWriter(tmp_path / "a.avi", 64, 32, 30)
    with pytest.raises(ValueError):
        VideoWriter(tmp_path / "a.mp4", 64, 32, 30, stereo="sideways")
    with VideoWriter(tmp_path / "b.mp4", 64, 32, 30) as w:
        with pytest.raises(ValueError):
            w.write(np.zeros((32, 64, 3), np.float32))
        w.write(np.zeros((32, 64, 3), np.uint8))
    assert list(tmp_path.iterdir()) == [tmp_path / "b.mp4"]


def test_writer_mov_and_ntsc_rate(tmp_path):
    path = tmp_path / "n.mov"
    with VideoWriter(path, 64, 32, 29.97, preset="fast") as w:
        for i in range(12):
            w.write(pattern(i, 64, 32))
    info = probe_video(path)
    assert info.container == "mov" and info.frame_count == 12
    assert info.fps == pytest.approx(30000 / 1001, abs=1e-3)
    assert info.spherical["v2"]["projection"] == "equirectangular"


# ---------------------------------------------------------------- bad inputs


def _audio_only(path: Path, codec: str) -> Path:
    c = av.open(str(path), "w")
    s = c.add_stream(codec, rate=44100)
    fmt = s.codec_context.format.name
    for k in range(10):
        f = av.AudioFrame(format=fmt, layout="mono", samples=1152 if codec == "mp2" else 1024)
        for plane in f.planes:
            plane.update(bytes(plane.buffer_size))
        f.sample_rate, f.pts = 44100, k * f.samples
        for p in s.encode(f):
            c.mux(p)
    for p in s.encode(None):
        c.mux(p)
    c.close()
    return path


def _zero_sample_mp4(src: Path, dst: Path) -> Path:
    """A real MP4 whose video track lists no samples (a stream with zero frames)."""
    from panocomp.engine.video.spherical_metadata import read_moov

    parsed = read_moov(src)
    stbl = parsed.tree.first(b"trak").first(b"mdia").first(b"minf").first(b"stbl")
    for box in stbl.children:
        if box.type in (b"stts", b"stss", b"stsc", b"stco", b"ctts"):
            box.payload = box.payload[:4] + bytes(4)
        elif box.type == b"stsz":
            box.payload = box.payload[:4] + bytes(8)
    dst.write_bytes(src.read_bytes()[:parsed.moov.offset] + parsed.tree.to_bytes())
    return dst


def _bad_inputs(tmp: Path, mp4: Path) -> dict[str, tuple[Path, str]]:
    (tmp / "text.mp4").write_text("this is not a video\n" * 40)
    ok, png = cv2.imencode(".png", np.zeros((32, 64, 3), np.uint8))
    (tmp / "image.mp4").write_bytes(png.tobytes())
    (tmp / "empty.mp4").write_bytes(b"")
    data = mp4.read_bytes()
    (tmp / "half.mp4").write_bytes(data[:len(data) // 2])  # moov is at the end: gone
    (tmp / "noise.mp4").write_bytes(np.random.default_rng(1).integers(0, 256, 5000, np.uint8).tobytes())
    (tmp / "folder.mp4").mkdir()
    c = av.open(str(tmp / "nostream.mp4"), "w")
    s = c.add_stream("libx264", rate=30)
    s.width, s.height, s.pix_fmt = 64, 32, "yuv420p"
    c.start_encoding()
    c.close()
    return {
        "missing": (tmp / "missing.mp4", "not found"),
        "folder": (tmp / "folder.mp4", "folder"),
        "text": (tmp / "text.mp4", "text"),
        "png": (tmp / "image.mp4", "still image"),
        "empty": (tmp / "empty.mp4", "empty"),
        "truncated": (tmp / "half.mp4", "truncated"),
        "noise": (tmp / "noise.mp4", "not a video"),
        "aac_mp4": (_audio_only(tmp / "sound.mp4", "aac"), "audio only"),
        "mp2_mka": (_audio_only(tmp / "sound.mka", "mp2"), "audio only"),
        "no_streams": (tmp / "nostream.mp4", "no streams"),
        "zero_frames": (_zero_sample_mp4(mp4, tmp / "zero.mp4"), "no frames"),
    }


BAD = ["missing", "folder", "text", "png", "empty", "truncated", "noise", "aac_mp4", "mp2_mka",
       "no_streams", "zero_frames"]


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory, mp4):
    return _bad_inputs(tmp_path_factory.mktemp("bad"), mp4)


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_clear_error(bad_inputs, case):
    path, needle = bad_inputs[case]
    for opener in (probe_video, VideoReader):
        with pytest.raises(InputError) as err:
            opener(path)
        text = str(err.value)
        assert str(path) in text and "\n" not in text
        assert needle in text, text
        assert err.value.path == str(path)


def test_truncated_with_moov_first_reports_decodable_frames(tmp_path):
    """Cut at half with the index up front: the frames whose bytes survived are the video."""
    full = make_video(tmp_path / "fast.mp4", n=40, gop=10, container_options={"movflags": "faststart"})
    data = full.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[:len(data) // 2])
    info = probe_video(cut)
    assert 5 < info.frame_count < 40
    # ... and the user is told the rest is missing (the complete file gets no warning)
    assert len(info.warnings) == 1 and f"only {info.frame_count} of the 40 frames" in info.warnings[0]
    assert probe_video(full).warnings == []
    from panocomp.engine.video import format_info

    assert "truncated" in format_info(info)
    seq = sequential(cut)
    assert len(seq) == info.frame_count
    assert [index_of(f) for f in seq] == list(range(info.frame_count))
    with VideoReader(cut) as r:
        for k in [info.frame_count - 1, 0, info.frame_count // 2]:
            assert np.array_equal(r.read(k), seq[k])
    # cut inside the first frame: nothing decodes
    tiny = tmp_path / "tiny.mp4"
    moov_end = data.index(b"mdat") + 64
    tiny.write_bytes(data[:moov_end])
    with pytest.raises(InputError, match="tiny.mp4"):
        probe_video(tiny)


# ---------------------------------------------------------------- projection


def _info(w: int, h: int, spherical: dict | None = None) -> VideoInfo:
    from panocomp.engine.video.probe import guess_projection

    return VideoInfo(path="/x/v.mp4", width=w, height=h, fps=30.0, frame_count=10, duration_s=1 / 3,
                     codec="h264", pix_fmt="yuv420p", bit_rate=None, container="mp4",
                     has_audio=False, spherical=spherical or {},
                     projection=guess_projection(w, h, spherical))


def test_check_projection():
    check_projection(_info(3840, 1920))
    check_projection(_info(640, 322))  # real files are close to, not exactly, 2:1
    assert _info(640, 322).projection.kind == "equirectangular"
    with pytest.raises(InputError) as err:
        check_projection(_info(640, 480))
    msg = str(err.value)
    assert "640×480" in msg and "1.33" in msg and "--force" in msg and "2:1" in msg
    assert msg.startswith("/x/v.mp4: ") and "\n" not in msg
    check_projection(_info(640, 480), force=True)
    with pytest.raises(InputError) as err:
        check_projection(_info(2048, 2048))
    assert "top-bottom stereo" in str(err.value) and "--eye top" in str(err.value)
    assert _info(2048, 2048).projection.kind == "stereo_top_bottom"
    check_projection(_info(2048, 2048), force=True)
    cube = _info(3000, 1500, {"v2": {"projection": "cubemap"}})
    assert cube.projection.kind == "unknown"
    with pytest.raises(InputError, match="cubemap"):
        check_projection(cube)
    assert isinstance(cube.projection, ProjectionGuess)


# ---------------------------------------------------------------- the real file


@pytest.mark.shared
def test_alcatraz_real_file():
    if not ALCATRAZ.exists():
        pytest.skip(f"{ALCATRAZ} not present")
    info = probe_video(ALCATRAZ)
    assert (info.width, info.height) == (640, 322)
    assert info.fps == pytest.approx(30.0, abs=0.01)
    assert abs(info.duration_s - 40.0) < 0.5
    assert info.frame_count == 1202  # fragmented MP4: the header states 0, counted from packets
    assert info.projection.kind == "equirectangular"
    check_projection(info)
    with VideoReader(ALCATRAZ) as r:
        wanted = [47, 0, 15, 31, 63, 700, 1201]
        seq = {i: f for i, f in r.frames() if i in wanted}  # one sequential pass from frame 0
        assert sorted(seq) == sorted(wanted)
        for k in wanted:
            assert np.array_equal(r.read(k), seq[k]), k
