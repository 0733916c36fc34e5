"""app.pipeline.export and `panocomp export`: frames before encoding (no objects: the input to
±1/255), the encoded file (frame count, rate, 360° metadata or none), an object changes its pixels
only, --frames, the source's audio kept, cancel leaves no file, the CLI's exit codes and lines.
Tiny clips (128×64, 12 frames) keep it fast; the light entry is written by hand."""
from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from panocomp.app.cli.main import main
from panocomp.app.pipeline import scene_edit
from panocomp.app.pipeline.composite import Compositor
from panocomp.app.pipeline.export import composited_frames, export_video, plan_export, read_ahead
from panocomp.engine.errors import Cancelled, UsageError
from panocomp.engine.progress import Progress
from panocomp.engine.project import create_project, save_project
from panocomp.engine.video import VideoReader, probe_video, read_spherical_metadata

from gl_skip import gl
from scene_inputs import FPS, FRAMES, SIZE, write_box_gltf, write_entries

RATE = 48000


def write_source(path: Path, n: int = FRAMES, audio: str | None = "aac") -> Path:
    """A textured clip (a bright bar moving 5 px a frame) with a 440 Hz tone in ``audio`` (None: silent film)."""
    w, h = SIZE
    c = av.open(str(path), "w")
    v = c.add_stream("libx264", rate=int(FPS))
    v.width, v.height, v.pix_fmt = w, h, "yuv420p"
    v.codec_context.options = {"crf": "12", "g": "4"}
    yy, xx = np.mgrid[0:h, 0:w]
    for i in range(n):
        img = np.stack([xx * 2, yy * 4, (xx + yy) % 256], -1).astype(np.uint8)
        img[:, (i * 5) % w:(i * 5) % w + 6] = 250
        f = av.VideoFrame.from_ndarray(img, format="rgb24")
        f.pts, f.time_base = i, Fraction(1, int(FPS))
        for p in v.encode(f):
            c.mux(p)
    for p in v.encode(None):
        c.mux(p)
    c.close()
    if audio:
        _add_tone(path, n / FPS, audio)
    return path


def _add_tone(path: Path, seconds: float, codec: str) -> None:
    """Rewrite ``path`` with a tone track beside its video (streams are declared before any packet)."""
    src = av.open(str(path))
    tmp = path.with_name("tone_" + path.name)
    out = av.open(str(tmp), "w")
    vin = src.streams.video[0]
    vout = out.add_stream_from_template(vin)
    a = out.add_stream(codec, rate=RATE)
    a.layout = "stereo"
    for pkt in src.demux(vin):
        if pkt.size:
            pkt.stream = vout
            out.mux(pkt)
    fmt = a.codec_context.format.name
    spf = a.codec_context.frame_size or 1024
    total, k = int(seconds * RATE), 0
    while k < total:
        m = min(spf, total - k)
        x = (0.3 * np.sin(2 * np.pi * 440 * (k + np.arange(m)) / RATE)).astype(np.float32)
        arr = np.stack([x, x]) if fmt == "fltp" else (np.stack([x, x], 1).reshape(1, -1) * 32767).astype(np.int16)
        af = av.AudioFrame.from_ndarray(arr, format=fmt, layout="stereo")
        af.sample_rate, af.pts = RATE, k
        for p in a.encode(af):
            out.mux(p)
        k += m
    for p in a.encode(None):
        out.mux(p)
    out.close()
    src.close()
    tmp.replace(path)


def write_light_extras(entry: Path) -> None:
    """A uniform grey probe and no key lights in the light entry (what `panocomp process` adds)."""
    from panocomp.lighting.prefilter import prefilter_ggx
    from panocomp.lighting.sh import project_sh9

    (entry / "probes").mkdir(exist_ok=True)
    chain = prefilter_ggx(np.full((32, 64, 3), 0.5, np.float32), levels=3, base_width=32)
    chain.save(entry / "probes" / "probe_00_ggx.npz")
    (entry / "probes" / "probes.json").write_text(json.dumps({"schema_version": 1, "probes": [
        {"position": [0.0, 1.5, 0.0], "ggx": "probe_00_ggx.npz", "sh9": project_sh9(chain.mips[0]).tolist()}]}))
    (entry / "lights.json").write_text(json.dumps({"schema_version": 1, "lights": []}))


def make_project(tmp_path: Path, audio: str | None = "aac", entries: bool = True, suffix: str = ".mp4"):
    video = write_source(tmp_path / f"video{suffix}", audio=audio)
    project = create_project(tmp_path / "proj", video, video_info=probe_video(video).to_dict())
    if entries:
        write_light_extras(write_entries(project, floor_y=None))
    return project


def with_box(project, tmp_path: Path):
    box = write_box_gltf(tmp_path / "box.glb")
    scene_edit.add_object(project, box, at=[0.0, 1.0, -2.0])
    save_project(project)
    return project


def decoded(path: Path) -> list[np.ndarray]:
    with VideoReader(path) as r:
        return [f for _, f in r.frames()]


def stream_facts(path: Path) -> dict:
    with av.open(str(path)) as c:
        facts = {}
        for s in c.streams:
            dur = float(s.duration * s.time_base) if s.duration else None
            facts[s.type] = {"codec": s.codec_context.name, "duration": dur}
        n = 0
        if c.streams.audio:       # every audio packet decodes
            for frame in c.decode(c.streams.audio[0]):
                n += frame.samples
            facts["audio"]["samples"] = n
    return facts


@pytest.fixture()
def project(tmp_path):
    return make_project(tmp_path)


# ---------------------------------------------------------------- frames before encoding


@gl
def test_no_objects_frames_are_the_input(project, tmp_path):
    plan = plan_export(project, tmp_path / "out.mp4")
    inputs = decoded(project.video_path)
    with Compositor(project) as comp, VideoReader(project.video_path) as reader:
        got = list(composited_frames(comp, reader, plan))
    assert [i for i, _ in got] == list(range(FRAMES))
    for (i, frame), src in zip(got, inputs):
        assert frame.shape == src.shape and frame.dtype == np.uint8
        assert np.abs(frame.astype(int) - src.astype(int)).max() <= 1, f"frame {i}"


@gl
def test_an_object_changes_its_pixels_only(project, tmp_path):
    with_box(project, tmp_path)
    plan = plan_export(project, tmp_path / "out.mp4", frames=(0, 2))
    inputs = decoded(project.video_path)
    with Compositor(project) as comp, VideoReader(project.video_path) as reader:
        for i, frame in composited_frames(comp, reader, plan):
            alpha = comp.renderer.render_equirect(comp.frame_scene(i), *SIZE[:2])[..., 3]
            changed = np.any(frame != inputs[i], axis=-1)
            assert 0 < alpha.astype(bool).mean() < 0.2
            assert not changed[alpha == 0].any(), f"frame {i}: pixels changed where no object is"
            assert changed[alpha > 0.99].mean() > 0.9


@gl
def test_one_renderer_and_one_upload_per_export(project, tmp_path, monkeypatch):
    from panocomp.engine.render import Renderer

    with_box(project, tmp_path)
    calls = {"renderer": 0, "load_asset": 0}
    init, load = Renderer.__init__, Renderer.load_asset

    def counted_init(self, *a, **kw):
        calls["renderer"] += 1
        init(self, *a, **kw)

    def counted_load(self, *a, **kw):
        calls["load_asset"] += 1
        return load(self, *a, **kw)

    monkeypatch.setattr(Renderer, "__init__", counted_init)
    monkeypatch.setattr(Renderer, "load_asset", counted_load)
    export_video(project, plan_export(project, tmp_path / "out.mp4", frames=(0, 4)))
    assert calls == {"renderer": 1, "load_asset": 1}


def test_read_ahead_keeps_order_and_stops_its_thread():
    import threading

    before = threading.active_count()
    assert list(read_ahead(iter(range(50)), depth=3)) == list(range(50))
    gen = read_ahead(iter(range(1000)), depth=2)
    assert [next(gen) for _ in range(5)] == [0, 1, 2, 3, 4]
    gen.close()
    assert threading.active_count() == before

    def broken():
        yield 1
        raise ValueError("decoder broke")

    with pytest.raises(ValueError, match="decoder broke"):
        list(read_ahead(broken()))


# ---------------------------------------------------------------- the encoded file


@gl
def test_equirect_export_file(project, tmp_path):
    out = tmp_path / "out.mp4"
    result = export_video(project, plan_export(project, out))
    assert result.path == out and result.frames == FRAMES and result.audio
    info = probe_video(out)
    assert (info.width, info.height, info.frame_count) == (*SIZE, FRAMES)
    assert info.fps == pytest.approx(FPS)
    meta = read_spherical_metadata(out)
    assert meta["v2"] and meta["v1"]
    for got, src in zip(decoded(out), decoded(project.video_path)):
        assert np.abs(got.astype(int) - src.astype(int)).mean() < 3.0       # only the encoder's loss
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mp4", "proj", "video.mp4"]


@gl
def test_perspective_export_has_no_360_metadata(project, tmp_path):
    out = tmp_path / "view.mp4"
    plan = plan_export(project, out, view_deg=(30.0, -10.0, 80.0), size=(96, 64), frames=(0, 3))
    assert plan.view.projection == "perspective"
    export_video(project, plan)
    info = probe_video(out)
    assert (info.width, info.height, info.frame_count) == (96, 64, 4)
    assert read_spherical_metadata(out) == {}


@gl
def test_frames_range_and_its_audio(project, tmp_path):
    out = tmp_path / "part.mp4"
    export_video(project, plan_export(project, out, frames=(3, 7)))
    got, src = decoded(out), decoded(project.video_path)
    assert len(got) == 5
    for k, frame in enumerate(got):      # each output frame is nearest to its own source frame
        err = [np.abs(frame.astype(int) - s.astype(int)).mean() for s in src]
        assert int(np.argmin(err)) == 3 + k
    facts = stream_facts(out)
    assert facts["audio"]["codec"] == "aac"
    assert facts["audio"]["samples"] / RATE == pytest.approx(5 / FPS, abs=0.05)


@gl
@pytest.mark.parametrize("codec, suffix", [("aac", ".mp4"), ("pcm_s16le", ".mov")])
def test_audio_kept(tmp_path, codec, suffix):
    """AAC is copied; PCM (which MP4 cannot hold) is re-encoded as AAC."""
    project = make_project(tmp_path, audio=codec, suffix=suffix)
    out = tmp_path / "out.mp4"
    assert export_video(project, plan_export(project, out)).audio
    facts = stream_facts(out)
    assert facts["audio"]["codec"] == "aac"
    assert facts["audio"]["samples"] / RATE == pytest.approx(FRAMES / FPS, abs=0.05)


@gl
def test_no_audio_in_the_source(tmp_path):
    project = make_project(tmp_path, audio=None)
    out = tmp_path / "out.mp4"
    assert not export_video(project, plan_export(project, out)).audio
    assert "audio" not in stream_facts(out)


@gl
@pytest.mark.parametrize("how", ["cancel", "interrupt"])
def test_cancel_leaves_no_file(project, tmp_path, how):
    out = tmp_path / "out.mp4"

    def listener(stage, done, total, text):
        if done == 4:
            if how == "cancel":
                progress.cancel()
            else:
                raise KeyboardInterrupt

    progress = Progress(listener)
    with pytest.raises(Cancelled if how == "cancel" else KeyboardInterrupt):
        export_video(project, plan_export(project, out), progress)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proj", "video.mp4"]


# ---------------------------------------------------------------- the plan


def test_plan_from_settings_and_flags(project, tmp_path):
    ex = project.settings.export
    ex.in_frame, ex.out_frame, ex.crf = 2, 5, 23
    plan = plan_export(project, tmp_path / "o.mp4")
    assert (plan.first, plan.last, plan.crf, plan.view.projection, plan.view.size) == (2, 5, 23, "equirect", None)
    plan = plan_export(project, tmp_path / "o.mp4", frames=(4, None), crf=30, size=(64, 32), stabilised=True)
    assert (plan.first, plan.last, plan.crf, plan.view.size, plan.view.stabilised) == (4, 5, 30, (64, 32), True)
    ex.projection, ex.width = "perspective", 320
    plan = plan_export(project, tmp_path / "o.mp4")
    assert plan.view.projection == "perspective" and plan.view.size == (320, 180)
    assert plan_export(project, tmp_path / "o.mp4", projection="equirect").view.size == (320, 160)


@pytest.mark.parametrize("kw, words", [
    ({"frames": (5, 12)}, "inside the video"),
    ({"frames": (6, 5)}, "inside the video"),
    ({"size": (65, 32)}, "even"),
    ({"out": "missing/o.mp4"}, "does not exist"),
])
def test_plan_refuses(project, tmp_path, kw, words):
    out = tmp_path / kw.pop("out", "o.mp4")
    with pytest.raises(UsageError, match=words):
        plan_export(project, out, **kw)


# ---------------------------------------------------------------- the command line


def _one_line_error(capsys, words: str) -> None:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err


@gl
def test_cli_exports(project, tmp_path, capsys):
    out = tmp_path / "cli.mp4"
    assert main(["export", str(project.root), str(out), "--frames", "2:4", "--crf", "28", "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert probe_video(out).frame_count == 3
    out = tmp_path / "cli_view.mp4"
    assert main(["export", str(project.root), str(out), "--perspective", "--view", "0,0,90", "--size", "64x48",
                 "--frames", "10:", "--quiet"]) == 0
    info = probe_video(out)
    assert (info.width, info.height, info.frame_count) == (64, 48, 2)


@pytest.mark.parametrize("extra, words", [
    (["--frames", "5:40"], "inside the video"),
    (["--frames", "five"], "--frames"),
    (["--view", "10,20"], "--view"),
    (["--perspective"], "--view"),
    (["--equirect", "--view", "0,0,90"], "exclude"),
    (["--size", "64x"], "--size"),
    (["--size", "65x32"], "even"),
    (["--crf", "99"], "--crf"),
])
def test_cli_bad_flags(project, tmp_path, capsys, extra, words):
    assert main(["export", str(project.root), str(tmp_path / "o.mp4"), *extra]) == 2
    _one_line_error(capsys, words)
    assert not (tmp_path / "o.mp4").exists()


def test_cli_bad_places(tmp_path, capsys):
    project = make_project(tmp_path, audio=None, entries=False)
    assert main(["export", str(project.root), str(tmp_path / "o.mp4")]) == 2
    _one_line_error(capsys, "panocomp process PROJECT")
    assert main(["export", str(project.root), str(tmp_path / "nowhere" / "o.mp4")]) == 2
    _one_line_error(capsys, "does not exist")
    assert main(["export", str(tmp_path / "no_project"), str(tmp_path / "o.mp4")]) == 2
    _one_line_error(capsys, "panocomp new")
