"""Full-resolution refinement (issue 18, deliverable 2) against the defaults, side by side.

    python bench/sfm_fullres.py [--reps 2] [--configs default: fr:full_res=True ...] [--seeds-data DIR]

Each configuration (``name:tracking_field=value,...``; an empty list = the defaults;
``name@path/to/full_resolution.py:...`` runs the pipeline with that file's refinement instead of
this checkout's, e.g. an older revision's from a ``git worktree``, side by side) tracks the
cached 1920 clips (circle 1920×60, tumble 1920×60, circle_jitter 1920×150) through
``bench/sfm.py``'s ``run_ours``, alternated clip by clip and repetition by repetition so that the
machine's load falls on all alike; errors (mm, after Sim(3) alignment) and wall ÷ full-size decode
(the decode measured in the same run) go to ``bench/results/sfm_fullres.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from common import machine  # noqa: E402


def _bench_sfm():
    """bench/sfm.py as a module (its name would shadow the package's sfm)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_sfm", ROOT / "bench" / "sfm.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CLIPS = {"circle_1920x60": ROOT / "bench/data/circle_1920_60_s1",
         "tumble_1920x60": ROOT / "bench/data/tumble_1920_60_s1",
         "circle_jitter_1920x150": ROOT / "bench/data/h18/circle_jitter_1920_150_s1"}


def parse(text: str):
    name, _, rest = text.partition(":")
    name, _, module = name.partition("@")
    values = {}
    for item in filter(None, rest.split(",")):
        k, v = item.split("=")
        values[k] = {"True": True, "False": False}.get(v, None) if v in ("True", "False") else \
            (int(v) if v.lstrip("-").isdigit() else float(v))
    return name, values, module or None


def _refiner(path: str | None):
    """``refine_full_resolution`` of this checkout, or of the file at ``path`` (loaded as a
    module of ``panocomp.sfm``, so that its relative imports are this checkout's)."""
    from panocomp.sfm import full_resolution

    if path is None:
        return full_resolution.refine_full_resolution
    import importlib.util

    spec = importlib.util.spec_from_file_location("panocomp.sfm._full_resolution_other", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.refine_full_resolution


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", nargs="+", default=["default:", "full_res:full_res=True"])
    ap.add_argument("--clips", nargs="+", default=list(CLIPS))
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--out", default="sfm_fullres.json")
    ap.add_argument("--seeds-data", type=Path, default=None,
                    help="also every clip rendered at 1920 by `sfm_seeds.py render --width 1920 --data DIR`")
    a = ap.parse_args()
    if a.seeds_data is not None:
        for seq in sorted((a.seeds_data / "seeds").glob("s*_1920_60")):
            CLIPS[seq.name] = seq
            if seq.name not in a.clips:
                a.clips.append(seq.name)
    bench = _bench_sfm()
    run_ours, results = bench.run_ours, bench.RESULTS
    configs = [parse(c) for c in a.configs]
    refiners = {module: _refiner(module) for _, _, module in configs}
    import panocomp.sfm.pipeline as pipeline

    rows: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(a.reps):
            for clip in a.clips:
                for name, values, module in configs:
                    pipeline.refine_full_resolution = refiners[module]
                    res = run_ours(CLIPS[clip], Path(tmp) / f"{clip}_{name}", tracking=values)
                    row = rows.setdefault(clip, {}).setdefault(name, {"config": values, "module": module,
                                                                      "runs": []})
                    row["runs"].append({k: res[k] for k in ("pos_mean_mm", "ends_mm", "middle_mm", "rot_mean_deg",
                                                            "wall_s", "decode_full_s", "ratio_to_decode",
                                                            "reproj_median_px", "registered", "stages_s")})
                    print(f"{clip} {name} rep {rep}: {res['pos_mean_mm']:.3f} mm, {res['wall_s']:.2f} s = "
                          f"{res['ratio_to_decode']:.2f}x decode", flush=True)
    for clip in rows.values():
        for row in clip.values():
            ratios = sorted(r["ratio_to_decode"] for r in row["runs"])
            row["pos_mean_mm"] = row["runs"][0]["pos_mean_mm"]
            row["ratio_to_decode_median"] = ratios[len(ratios) // 2]
            fr = sorted(r["stages_s"].get("full_resolution_s", 0.0) / r["decode_full_s"] for r in row["runs"])
            row["full_resolution_to_decode_median"] = fr[len(fr) // 2]
            tk = sorted((r["stages_s"].get("tracking_s", 0.0) + r["stages_s"].get("full_resolution_s", 0.0))
                        / r["decode_full_s"] for r in row["runs"])
            row["track_stage_to_decode_median"] = tk[len(tk) // 2]
    payload = {"machine": machine(), "command": " ".join(sys.argv), "rows": rows}
    (results / a.out).write_text(json.dumps(payload, indent=2))
    print(json.dumps({c: {n: (r["pos_mean_mm"], r["ratio_to_decode_median"], r["full_resolution_to_decode_median"],
                              r["track_stage_to_decode_median"]) for n, r in v.items()}
                      for c, v in rows.items()}, indent=1))


if __name__ == "__main__":
    main()
