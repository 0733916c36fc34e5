"""The SfM solve alone, old against new settings, on tracks already saved by a run.

    python bench/sfm_solve.py [--configs old:presplit_iterations=0 new:] [--reps 2] [--seeds 0 … 19]

Each clip's saved ``tracks.npz`` (the 1920 benchmark clips' ``ours_default`` runs and the varied
seeds' ``w640_f800_split1_warp1`` runs) is reconstructed once per configuration per repetition,
the configurations alternated in one process, so both see the same tracks and the same load. CPU
time is ``time.process_time`` (the least of the repetitions; the machine is shared, wall time
is not comparable); the error is the mean camera-centre error after Sim(3) alignment (mm).
A configuration is ``name:key=value,…`` over ``sfm.bundle`` parameters, or ``section.key=value`` of
another ``SfmParams`` section (``keyframes.min_parallax_deg=4``); empty: the defaults.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine  # noqa: E402

from panocomp.engine.geometry import read_tum  # noqa: E402

DATA = ROOT / "bench" / "data"
RESULTS = ROOT / "bench" / "results"
CLIPS = {"circle_1920x60": DATA / "circle_1920_60_s1", "tumble_1920x60": DATA / "tumble_1920_60_s1",
         "circle_jitter_1920x150": DATA / "h18" / "circle_jitter_1920_150_s1"}
SEED_RUN = "w640_f800_split1_warp1"


def clips(seeds) -> dict:
    """name: (tracks.npz, groundtruth.tum) of every clip that has both."""
    out = {n: (d / "ours_default" / "tracks.npz", d / "groundtruth.tum") for n, d in CLIPS.items()}
    for s in seeds:
        for run in sorted((DATA / "seeds_runs").glob(f"s{s:02d}_*_{SEED_RUN}")):
            name = run.name[: -len(SEED_RUN) - 1]
            out[name] = (run / "tracks.npz", DATA / "seeds" / name / "groundtruth.tum")
    return {n: v for n, v in out.items() if v[0].is_file() and v[1].is_file()}


def parse_config(text: str):
    """``name:key=value,…`` → (name, {(section, key): value typed as its default}); a key is an
    ``sfm.bundle`` parameter or ``section.key`` of another ``SfmParams`` section."""
    from panocomp.sfm.params import SfmParams

    name, _, rest = text.partition(":")
    defaults = SfmParams()
    upd = {}
    for item in filter(None, rest.split(",")):
        k, _, v = item.partition("=")
        section, _, key = k.rpartition(".")
        section = section or "bundle"
        upd[(section, key)] = type(getattr(getattr(defaults, section), key))(v)
    return name, upd


def main():
    from panocomp.sfm.params import SfmParams
    from panocomp.sfm.reconstruct import reconstruct
    from panocomp.sfm.tracks import Tracks
    from sfm_seeds import _bench_sfm

    evaluate = _bench_sfm().evaluate
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", nargs="+", default=["old:presplit_iterations=0", "new:"])
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(20)))
    ap.add_argument("--out", default="sfm_solve_ab.json")
    args = ap.parse_args()
    configs = [parse_config(c) for c in args.configs]
    rows = {}
    for name, (tracks_path, gt_path) in clips(args.seeds).items():
        t = Tracks.load(tracks_path)
        b, gt = t.bearings(), read_tum(gt_path)
        row = {}
        for _ in range(args.reps):
            for cname, upd in configs:
                p = SfmParams()
                for (section, key), v in upd.items():
                    setattr(getattr(p, section), key, v)
                c = time.process_time()
                rec = reconstruct(t.frame, t.track, b, t.n_frames, 30.0, p)
                cpu = time.process_time() - c
                e = evaluate(gt, np.arange(t.n_frames), rec.trajectory.centres, rec.trajectory.rotations)
                r = row.setdefault(cname, {"cpu_s": [], "pos_mean_mm": e["pos_mean_mm"],
                                           "keyframes": int(len(rec.keyframes)),
                                           "split_rounds_done": len(rec.report["track_splitting"])})
                r["cpu_s"].append(cpu)
        rows[name] = row
        print(name, "  ".join(f"{c}: {min(r['cpu_s']):.2f} s {r['pos_mean_mm']:.4f} mm" for c, r in row.items()),
              flush=True)
        payload = {"machine": machine(), "configs": args.configs, "rows": rows}
        (RESULTS / args.out).write_text(json.dumps(payload, indent=1) + "\n")


def markdown(results: Path) -> list[str]:
    """Tables of every sfm_solve_*.json for bench/sfm.py report."""
    lines = []
    for f in sorted(results.glob("sfm_solve_*.json")):
        d = json.loads(f.read_text())
        names = [c.partition(":")[0] for c in d["configs"]]
        m = d["machine"]
        a, rest = names[0], names[1:]
        lines += [f"## {f.stem}: the SfM solve alone on saved tracks, {' vs '.join(d['configs'])}", "",
                  f"Machine: {m['cpu']}, {m['cores']} cores; date {m['date']}; command `{m['command']}`; "
                  "CPU s = least time.process_time of the repetitions, configurations alternated.", "",
                  "| clip | " + " | ".join(f"{n} CPU s | {n} mm" for n in names)
                  + "".join(f" | CPU {n}/{a} | mm {n}/{a}" for n in rest) + " |",
                  "|---|" + "---|---|" * len(names) + "---|---|" * len(rest)]
        ratios = {n: ([], []) for n in rest}
        for clip, row in d["rows"].items():
            cells = " | ".join(f"{min(row[n]['cpu_s']):.2f} | {row[n]['pos_mean_mm']:.3f}" for n in names)
            for n in rest:
                ratios[n][0].append(min(row[n]["cpu_s"]) / min(row[a]["cpu_s"]))
                ratios[n][1].append(row[n]["pos_mean_mm"] / row[a]["pos_mean_mm"])
                cells += f" | {ratios[n][0][-1]:.2f} | {ratios[n][1][-1]:.3f}"
            lines.append(f"| {clip} | {cells} |")
        lines.append("")
        for n, (cpu_r, mm_r) in ratios.items():
            lines.append(f"- {n}/{a}: CPU median {np.median(cpu_r):.2f} (range {min(cpu_r):.2f}–{max(cpu_r):.2f}); "
                         f"error median {np.median(mm_r):.3f}, worst {max(mm_r):.3f}, best {min(mm_r):.3f}; "
                         f"{sum(r > 1.05 for r in mm_r)} of {len(mm_r)} clips more than 5 % worse.")
        lines.append("")
    return lines


if __name__ == "__main__":
    main()
