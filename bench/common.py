"""What every benchmark result records (the machine, the command and the date), the synthetic
sequences the SfM and render benchmarks share, and the processed synthetic room the light
benchmarks share."""
from __future__ import annotations

import os
import platform
import sys
from datetime import date
from pathlib import Path


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "date": date.today().isoformat(),
            "command": " ".join(["python", Path(sys.argv[0]).as_posix()] + sys.argv[1:])}


SHARED_TUM = Path(__file__).resolve().parents[2] / "shared" / "assets" / "trajectories" / "tum_fr1_xyz_groundtruth.txt"


def ensure_sequence(data: Path, name: str, frames: int, width: int, seed: int) -> Path:
    out = data / f"{name}_{width}_{frames}_s{seed}"
    if (out / "video.mp4").is_file() and (out / "groundtruth.tum").is_file():
        return out
    from panocomp.engine.synth import render_synthetic

    path = f"tum:{SHARED_TUM}" if name == "tum" else name
    if name == "tum" and not SHARED_TUM.is_file():
        raise SystemExit(f"{SHARED_TUM} is missing: skip the tum row with --paths")
    print(f"rendering {out.name} …", flush=True)
    render_synthetic(out, path=path, frames=frames, width=width, seed=seed)
    return out


def processed_synthetic_room(root: Path, seed: int, light: str, frames: int, width: int,
                             camera_height_known: bool = False, env_width: int = 64,
                             response_known: bool = False):
    """``panocomp synth`` a room into ``root/footage``, make it a project and process it (tracking
    and SfM included); ``response_known``: settings.camera_response set to the generator's tone
    curve, as a user who knows the camera's curve sets it. Returns (render result, light cache
    entry, process seconds)."""
    import time

    from panocomp.engine.project import create_project, load_project, save_project
    from panocomp.engine.synth import render_synthetic
    from panocomp.engine.video import probe_video
    from panocomp.app.pipeline import light_result, run_process

    res = render_synthetic(root / "footage", path="circle_jitter", frames=frames, width=width, seed=seed,
                           light=light, samples=2, env_width=env_width)
    project = create_project(root, res.video, video_info=probe_video(res.video).to_dict(), force=True)
    if camera_height_known:           # as a user who measured the rig
        project.settings.camera_height_m = float(res.scene["camera_height"])
    if response_known:
        project.settings.camera_response = true_response(res.scene).name
    save_project(project)
    t = time.perf_counter()
    run_process(load_project(root))
    return res, light_result(load_project(root)), time.perf_counter() - t


def true_response(scene: dict):
    """The engine.camera_response curve of a ``panocomp synth`` video (its scene.json's tone)."""
    from panocomp.engine.camera_response import parse_response

    tone = scene["tone"]
    assert tone["curve"] == "reinhard_extended" and tone["oetf"] == "srgb", tone
    return parse_response(f"shoulder:{tone['white']:g}")


def run_rooms(description: str, one_room, default_seeds: list[int], argv=None) -> tuple[list[dict], Path]:
    """The light benchmarks' command line (``--seeds``, ``--out``): ``one_room(seed, tmp)`` for
    each seed in a temporary folder, each row printed as it comes. Returns (rows, results folder)."""
    import argparse
    import json
    import tempfile

    root = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=description.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=default_seeds)
    ap.add_argument("--out", default=str(root / "bench" / "results"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in args.seeds:
            rows.append(one_room(s, Path(tmp)))
            print(json.dumps(rows[-1]), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return rows, out
