"""The `panocomp` command line as a user runs it: real processes, exit codes, one-line errors."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ALCATRAZ = ROOT.parent / "shared" / "assets" / "video" / "alcatraz_walk_ricoh_640x322.mp4"


def panocomp(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "panocomp.app", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd or ROOT, env=env, timeout=300)


def write_video(path, w=128, h=64, n=12, fps=30):
    from panocomp.engine.video import VideoWriter

    with VideoWriter(path, w, h, fps) as vw:
        for i in range(n):
            img = np.zeros((h, w, 3), np.uint8)
            img[:, (i * 5) % w:(i * 5) % w + 8] = 255
            img[..., 1] = np.arange(w, dtype=np.uint8)[None] * 2
            vw.write(img)


@pytest.mark.shared
def test_info_on_real_clip():
    if not ALCATRAZ.is_file():
        pytest.skip("../shared/assets not present")
    r = panocomp("info", ALCATRAZ)
    assert r.returncode == 0, r.stderr
    assert "640×322" in r.stdout and "equirectangular" in r.stdout and "30" in r.stdout
    info = json.loads(panocomp("info", ALCATRAZ, "--json").stdout)
    assert (info["width"], info["height"]) == (640, 322)
    assert abs(info["fps"] - 30) < 0.01 and 1190 <= info["frame_count"] <= 1210
    assert info["projection"]["kind"] == "equirectangular"


def bad_inputs(tmp_path):
    text = tmp_path / "notes.mp4"
    text.write_text("hello, not a video\n")
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    png = tmp_path / "picture.mp4"
    import cv2

    cv2.imwrite(str(tmp_path / "p.png"), np.zeros((8, 8, 3), np.uint8))
    png.write_bytes((tmp_path / "p.png").read_bytes())
    good = tmp_path / "good.mp4"
    write_video(good)
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    square = tmp_path / "square.mp4"
    write_video(square, 96, 96)
    return [tmp_path / "missing.mp4", text, empty, png, truncated, square]


def test_bad_videos_one_line_exit_2(tmp_path):
    for path in bad_inputs(tmp_path):
        for cmd in (["info", path], ["new", tmp_path / f"proj_{path.stem}", path]):
            if cmd[0] == "info" and path.stem == "square":
                continue  # info describes any video; refusing 1:1 is for commands that use it
            r = panocomp(*cmd)
            assert r.returncode == 2, (cmd, r.stdout, r.stderr)
            lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("[")]
            assert len(lines) == 1 and path.name in lines[0], (cmd, r.stderr)
            assert "Traceback" not in r.stderr


def test_new_creates_project(tmp_path):
    video = tmp_path / "shot.mp4"
    write_video(video)
    r = panocomp("new", tmp_path / "proj", video)
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "proj" / "project.json").read_text())
    assert data["schema_version"] == 1 and data["video"].endswith("shot.mp4")
    assert (tmp_path / "proj" / "cache").is_dir()
    again = panocomp("new", tmp_path / "proj", video)
    assert again.returncode == 2 and "project.json" in again.stderr


@pytest.mark.gl
def test_synth_command_writes_everything(tmp_path):
    out = tmp_path / "s"
    r = panocomp("synth", out, "--path", "circle", "--frames", "4", "--width", "128", "--quiet")
    assert r.returncode == 0, r.stderr
    for name in ("video.mp4", "groundtruth.tum", "points.ply", "scene.json"):
        assert (out / name).is_file()
    assert len(list((out / "env").glob("*.exr"))) == 4
    info = json.loads(panocomp("info", out / "video.mp4", "--json").stdout)
    assert info["frame_count"] == 4 and info["spherical"]  # 360° metadata written
    bad = panocomp("synth", tmp_path / "t", "--path", "zigzag", "--frames", "2", "--width", "64")
    assert bad.returncode == 2 and "zigzag" in bad.stderr and "Traceback" not in bad.stderr
    odd = panocomp("synth", tmp_path / "u", "--frames", "2", "--width", "65")
    assert odd.returncode == 2 and "Traceback" not in odd.stderr


@pytest.mark.gl
def test_demo_builds_a_loadable_project(tmp_path):
    r = panocomp("demo", tmp_path / "demo", "--quiet", "--no-process")
    assert r.returncode == 0, r.stderr
    from panocomp.engine.project import load_project

    project = load_project(tmp_path / "demo")
    assert project.video_path.is_file() and project.video_info["frame_count"] > 0
    again = panocomp("demo", tmp_path / "demo", "--quiet", "--no-process")  # reused, not re-rendered
    assert again.returncode == 0 and "demo project ready" in again.stdout


def test_track_degenerate_videos(tmp_path):
    """Black video: one-line error; a static camera: a clear 'rotation only' result, no NaN."""
    import cv2

    from panocomp.engine.video import VideoWriter

    black = tmp_path / "black.mp4"
    with VideoWriter(black, 256, 128, 30) as w:
        for _ in range(5):
            w.write(np.zeros((128, 256, 3), np.uint8))
    r = panocomp("track", black, "--out", tmp_path / "t_black", "--quiet")
    assert r.returncode == 2 and "black.mp4" in r.stderr and "blank" in r.stderr
    img = cv2.GaussianBlur((np.random.default_rng(0).random((128, 256, 3)) * 255).astype(np.uint8), (5, 5), 1)
    static = tmp_path / "static.mp4"
    with VideoWriter(static, 256, 128, 30) as w:
        for _ in range(12):
            w.write(img)
    r = panocomp("track", static, "--out", tmp_path / "t_static", "--quiet")
    assert r.returncode == 0 and "rotation only" in r.stdout, r.stderr
    from panocomp.engine.geometry import read_tum

    traj = read_tum(tmp_path / "t_static" / "trajectory.tum")
    assert len(traj) == 12 and np.all(traj.centres == 0)
    report = json.loads((tmp_path / "t_static" / "report.json").read_text())
    assert report["scale"].startswith("none")


def test_settings_shows_sets_validates_and_resets(tmp_path):
    video = tmp_path / "shot.mp4"
    write_video(video)
    assert panocomp("new", tmp_path / "proj", video).returncode == 0
    shown = panocomp("settings", tmp_path / "proj")
    assert shown.returncode == 0 and json.loads(shown.stdout)["level"] == "auto"
    r = panocomp("settings", tmp_path / "proj", "probe_segments=4", "level=vertical_lines",
                 "ground_selection=[3, 17, 42]", "camera_height_m=1.6", "camera_response=Shoulder:16")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "proj" / "project.json").read_text())["settings"]
    assert (s["probe_segments"], s["level"], s["ground_selection"], s["camera_height_m"], s["camera_response"]) == \
        (4, "vertical_lines", [3, 17, 42], 1.6, "shoulder:16")
    for bad, says in [("level=tilted", "settings.level: unknown value 'tilted'"),
                      ("probe_segments=0", "settings.probe_segments: must be at least 1"),
                      ("colour=red", "unknown setting 'colour'"), ("probe_segments", "expected KEY=VALUE"),
                      ("camera_response=sepia", "settings.camera_response: camera_response 'sepia': not a curve")]:
        r = panocomp("settings", tmp_path / "proj", bad)
        assert r.returncode == 2 and says in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert json.loads((tmp_path / "proj" / "project.json").read_text())["settings"] == s   # untouched
    assert panocomp("settings", tmp_path / "proj", "level=null", "probe_segments=null").returncode == 0
    s = json.loads((tmp_path / "proj" / "project.json").read_text())["settings"]
    assert s["level"] == "auto" and s["probe_segments"] is None


def test_full_resolution_tracking_is_a_setting_and_a_track_flag(tmp_path):
    """``settings full_resolution=true`` makes the track stage refine at the video's size: its
    options say so and its cache key changes (so Process reruns it); ``track --full-res`` too."""
    from panocomp.app.cli.main import build_parser
    from panocomp.app.pipeline.stage_inputs import track_key, track_options
    from panocomp.engine.project import load_project

    video = tmp_path / "shot.mp4"
    write_video(video)
    assert panocomp("new", tmp_path / "proj", video).returncode == 0
    before = load_project(tmp_path / "proj")
    assert not track_options(before).tracking.full_res
    assert panocomp("settings", tmp_path / "proj", "full_resolution=true").returncode == 0
    after = load_project(tmp_path / "proj")
    assert after.settings.full_resolution and track_options(after).tracking.full_res
    assert track_key(after) != track_key(before)
    r = panocomp("settings", tmp_path / "proj", "full_resolution=maybe")
    assert r.returncode == 2 and "settings.full_resolution" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    args = build_parser().parse_args(["track", str(video), "--out", str(tmp_path / "t"), "--full-res"])
    assert args.full_res and not build_parser().parse_args(["track", str(video), "--out", "x"]).full_res
