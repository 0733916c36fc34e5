"""The track stage's speed, an older checkout against this one, side by side (issue 18's ≤ 6× decode).

    python bench/sfm_speed.py --old-tree /tmp/wt/sfm [--reps 3] [--seeds] [--out sfm_speed.json]

``--old-tree``: the ``sfm`` folder of an older commit's ``git worktree``. Each run is its own
process; old and new alternate clip by clip and the order flips every repetition. Results go to
bench/results/ (``speed_table`` renders them for sfm_speed.md).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import sfm_seeds  # noqa: E402
from common import ensure_sequence, machine  # noqa: E402

from panocomp.engine.geometry import read_tum  # noqa: E402

_SFM = sfm_seeds._bench_sfm()          # bench/sfm.py (its name would shadow the package's sfm)
ROOT, decode_floor, evaluate, write_json = _SFM.ROOT, _SFM.decode_floor, _SFM.evaluate, _SFM.write_json


SPEED_ROWS = [("circle", 60, ROOT / "bench" / "data"), ("tumble", 60, ROOT / "bench" / "data"),
              ("circle_jitter", 150, ROOT / "bench" / "data" / "h18")]
"""The issue-18 speed rows: 1920×960 clips (the 150-frame one rendered with --data data/h18)."""


def _use_sfm_tree(tree: str) -> None:
    """Import ``panocomp.sfm`` from another checkout's ``sfm`` folder (an older commit's, from a
    ``git worktree``): the editable install's path mapping is pointed there. Only sfm moves; the
    engine stays this checkout's."""
    import sys

    for mod in list(sys.modules.values()):
        mapping = getattr(mod, "MAPPING", None)
        if getattr(mod, "__name__", "").startswith("__editable__") and isinstance(mapping, dict) \
                and "panocomp.sfm" in mapping:
            if any(m == "panocomp.sfm" or m.startswith("panocomp.sfm.") for m in sys.modules):
                raise SystemExit("panocomp.sfm was imported before --tree took effect")
            mapping["panocomp.sfm"] = str(Path(tree).resolve())
            return
    raise SystemExit("--tree needs panocomp installed in editable mode (pip install -e .)")


def cmd_speed_one(args):
    """One process, one clip: the track stage at the defaults (after a short warm-up run), then
    merely decoding the video; a JSON line (used by ``speed``)."""
    if args.tree:
        _use_sfm_tree(args.tree)
    from panocomp.sfm.params import TrackOptions
    from panocomp.sfm.pipeline import track_video

    seq = Path(args.clip)
    video = seq / "video.mp4"
    out = args.data / "speed_runs" / (args.run_tag or "run") / seq.name
    warm = TrackOptions()
    warm.stop = 8
    track_video(video, out.with_name(out.name + "_warm"), warm)
    t, cpu = time.perf_counter(), time.process_time()
    rec = track_video(video, out, TrackOptions())
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    dec = decode_floor(video)
    gt = read_tum(seq / "groundtruth.tum")
    e = evaluate(gt, np.arange(len(rec.trajectory.centres)), rec.trajectory.centres, rec.trajectory.rotations)
    rep = rec.report
    print(json.dumps({"tag": args.run_tag, "clip": seq.name, "wall_s": wall, "cpu_s": cpu, "decode_full_s": dec,
                      "ratio_to_decode": wall / dec, "pos_mean_mm": e["pos_mean_mm"], "ends_mm": e["ends_mm"],
                      "middle_mm": e["middle_mm"], "points": rep["points"],
                      "reproj_median_px": rep["reprojection_error_px"]["median"],
                      "stages_s": rep["timings_s"]}), flush=True)


def cmd_speed(args):
    """The track stage of an older checkout (``--old-tree``: its sfm folder) against this one's,
    side by side: one process per run, old and new alternated clip by clip (the order flipped
    every repetition), each run's time over merely decoding the same video right after it. Rows:
    the three 1920×960 clips (``SPEED_ROWS``), and with ``--seeds`` the 20 varied 640×60 seeds
    (their errors; their times are not what the target is about)."""
    import subprocess
    import sys

    clips = [ensure_sequence(d, name, frames, 1920, 1) for name, frames, d in SPEED_ROWS]
    if args.seeds:
        clips += [sfm_seeds.seq_dir(args.data, s, 640, 60) for s in range(20)]
    tags = [("old", args.old_tree), ("new", "")]
    runs = []
    for rep in range(args.reps):
        for clip in clips:
            for tag, tree in (tags if rep % 2 == 0 else tags[::-1]):
                cmd = [sys.executable, __file__, "--one", "--clip", str(clip), "--run-tag", tag,
                       "--data", str(args.data)] + (["--tree", tree] if tree else [])
                p = subprocess.run(cmd, capture_output=True, text=True)
                line = [x for x in p.stdout.splitlines() if x.startswith("{")]
                if p.returncode or not line:
                    raise SystemExit(f"{tag} {clip.name} failed:\n{p.stderr[-3000:]}")
                r = json.loads(line[-1])
                r["rep"] = rep
                runs.append(r)
                print(f"{tag} {r['clip']}: {r['wall_s']:.2f} s, decode {r['decode_full_s']:.2f} s, "
                      f"{r['ratio_to_decode']:.2f}× decode, {r['pos_mean_mm']:.4f} mm", flush=True)
                write_json(args.out, {"machine": machine(), "old_tree": args.old_tree, "runs": runs,
                                      "summary": speed_summary(runs)})
    print(json.dumps(speed_summary(runs), indent=1))


def speed_summary(runs: list) -> dict:
    """Per clip and version: medians over the repetitions; the 20 seeds' mean/median/worst error."""
    out = {}
    for r in runs:
        out.setdefault(r["clip"], {}).setdefault(r["tag"], []).append(r)
    rows = {}
    for clip, by in out.items():
        rows[clip] = {tag: {"ratio_to_decode": float(np.median([r["ratio_to_decode"] for r in rr])),
                            "wall_s": float(np.median([r["wall_s"] for r in rr])),
                            "decode_full_s": float(np.median([r["decode_full_s"] for r in rr])),
                            "cpu_s": float(np.median([r["cpu_s"] for r in rr])),
                            "pos_mean_mm": rr[0]["pos_mean_mm"], "points": rr[0]["points"], "runs": len(rr)}
                      for tag, rr in by.items()}
    seeds = {}
    for tag in ("old", "new"):
        e = [v[tag]["pos_mean_mm"] for k, v in rows.items() if k.startswith("s") and tag in v]
        if e:
            seeds[tag] = {"mean": float(np.mean(e)), "median": float(np.median(e)), "worst": float(np.max(e)),
                          "n": len(e)}
    return {"rows": rows, "seeds": seeds}


def speed_table(payload: dict) -> list[str]:
    """Markdown rows of a ``speed`` result: per clip, old and new medians side by side."""
    lines = ["| clip | old × decode | new × decode | old wall s | new wall s | decode s (old / new runs) "
             "| old CPU s | new CPU s | old mm | new mm | points old / new | runs |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for clip, r in payload["summary"]["rows"].items():
        o, n = r.get("old"), r.get("new")
        if not (o and n):
            continue
        lines.append(f"| {clip} | {o['ratio_to_decode']:.2f} | **{n['ratio_to_decode']:.2f}** | {o['wall_s']:.2f} | "
                     f"{n['wall_s']:.2f} | {o['decode_full_s']:.2f} / {n['decode_full_s']:.2f} | {o['cpu_s']:.2f} | "
                     f"{n['cpu_s']:.2f} | {o['pos_mean_mm']:.4f} | {n['pos_mean_mm']:.4f} | {o['points']} / {n['points']} "
                     f"| {o['runs']} + {n['runs']} |")
    seeds = payload["summary"].get("seeds", {})
    if seeds:
        lines += ["", "20 varied seeds (640×60), mean / median / worst camera-centre error: "
                  + "; ".join(f"{tag} {v['mean']:.3f} / {v['median']:.3f} / {v['worst']:.3f} mm"
                              for tag, v in seeds.items())]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old-tree", help="the sfm folder of the older checkout (a git worktree's)")
    ap.add_argument("--reps", type=int, default=3, help="repetitions (old and new alternated)")
    ap.add_argument("--seeds", action="store_true", help="the 20 varied 640×60 seeds too")
    ap.add_argument("--out", default="sfm_speed.json", help="result file in bench/results")
    ap.add_argument("--data", type=Path, default=ROOT / "bench" / "data")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--clip", help=argparse.SUPPRESS)
    ap.add_argument("--tree", help=argparse.SUPPRESS)
    ap.add_argument("--run-tag", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        cmd_speed_one(args)
    elif not args.old_tree:
        ap.error("--old-tree is needed (the older checkout's sfm folder)")
    else:
        cmd_speed(args)


if __name__ == "__main__":
    main()
