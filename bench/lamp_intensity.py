"""Benchmark: a lamp's intensity as the light stage reports it, against the renderer's truth.

For each seed a synthetic lamp-lit room (``panocomp synth --light lamp``, 90 frames, 512×256) is
made into a project (camera height given, as a user who measured the rig) and processed. The
key light is then refined twice from the same probes and lamp position:

- ``probe HDR``: the lamp's energy in the inverse-tone-mapped probe maps (what the light stage did
  before lighting.floor_falloff);
- ``floor falloff``: the slope over intercept of the floor's radiance against cos θ / r².

Reported: estimated / true irradiance from the lamp at the probes (luminance; median over the
probes for the truth, exposure × I / d² with the renderer's exposure — its tone curve is close to
linear below the clip), and the lamp's colour error (angle between RGB vectors). Run by hand:
``python bench/lamp_intensity.py [--seeds 5 11 21 …] [--response known] [--out DIR]``; results go
to bench/results/ (or DIR). ``--response known``: each project told the generator's camera curve
(settings.camera_response shoulder:W, as a user who knows the camera; the truth then in its units,
exposure × I / W).
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import machine, processed_synthetic_room, run_rooms  # noqa: E402

from panocomp.engine.colour import LUMA  # noqa: E402
DEFAULT_SEEDS = [200, 201, 202, 203, 204, 205, 206, 207]   # not the rooms the thresholds were set on (5–96)


def one_room(seed: int, tmp: Path, response_known: bool = False) -> dict:
    from panocomp.engine.geometry import read_tum
    from panocomp.engine.io import load_npz
    from panocomp.lighting.key_light_video import estimate_key_light_video
    from panocomp.lighting.probes import load_probes
    from panocomp.lighting.light_intensity import measure_intensities

    root = tmp / f"room{seed}"
    res, entry, process_s = processed_synthetic_room(root, seed, "lamp", frames=90, width=512,
                                                     camera_height_known=True, env_width=128,
                                                     response_known=response_known)
    ground = json.loads((entry / "ground.json").read_text())
    stab = load_npz(entry / "stabilisation.npz")
    levelled = read_tum(entry / "trajectory_levelled.tum")
    found = estimate_key_light_video(res.video, stab["rotations"], levelled.centres, max_lights=1)
    lamps = [lt for lt in found if lt.position is not None]
    scene = res.scene
    units = 1.0 / scene["tone"]["white"] if response_known else 1.0     # the camera's clip = 1
    truth = units * scene["tone"]["exposure"] * np.asarray(scene["light"]["lamp_intensity"], np.float64)
    gt_pos = np.asarray(scene["light"]["lamp_position"], np.float64)
    gt_traj = read_tum(root / "footage" / "groundtruth.tum")
    probes_doc = load_probes(entry / "probes")
    d2 = np.array([np.sum((gt_pos - gt_traj.centres[pr["frame"]]) ** 2) for pr in probes_doc["probes"]])
    true_at_probes = np.median(truth[None, :] / d2[:, None], axis=0)
    written = json.loads((entry / "lights.json").read_text())["lights"]
    row = {"seed": seed, "process_s": round(process_s, 1), "lamp_found": bool(lamps),
           "true_at_probes": true_at_probes.tolist(),
           "lights_json": [(lt["kind"], lt.get("found_by", "seen")) for lt in written]}
    if not lamps:
        return row
    for name, floor in (("probe_hdr", None), ("floor_falloff", ground.get("floor_y_levelled"))):
        lights = copy.deepcopy(lamps[:1])
        measure_intensities(lights, entry / "probes", probes_doc, floor)
        est = np.asarray(lights[0].intensity, np.float64)
        cos = float(est @ true_at_probes / max(np.linalg.norm(est) * np.linalg.norm(true_at_probes), 1e-30))
        row[name] = {"ratio": float(est @ LUMA / (true_at_probes @ LUMA)),
                     "colour_error_deg": float(np.degrees(np.arccos(np.clip(cos, -1, 1)))),
                     "source": lights[0].intensity_source}
    return row


def main(argv=None) -> int:
    import argparse
    import functools

    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--response", choices=["assumed", "known"], default="assumed")
    known, rest = pre.parse_known_args(argv)
    rows, out = run_rooms(__doc__, functools.partial(one_room, response_known=known.response == "known"),
                          DEFAULT_SEEDS, rest)
    summary = {}
    for name in ("probe_hdr", "floor_falloff"):
        r = np.array([row[name]["ratio"] for row in rows if name in row])
        c = np.array([row[name]["colour_error_deg"] for row in rows if name in row])
        if len(r):
            summary[name] = {"n": int(len(r)), "median_ratio": float(np.median(r)),
                             "median_abs_log2_ratio": float(np.median(np.abs(np.log2(r)))),
                             "worst_ratio": float(r[np.argmax(np.abs(np.log(r)))]),
                             "median_colour_error_deg": float(np.median(c))}
    doc = {"machine": machine(), "rows": rows, "summary": summary}
    (out / "lamp_intensity.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# Lamp intensity in synthetic lamp rooms", "",
             f"- machine: {doc['machine']['cpu']}, {doc['machine']['cores']} cores; "
             f"{doc['machine']['date']}; `{doc['machine']['command']}`",
             "- ratio: estimated / true irradiance from the lamp at the probes (luminance); "
             "colour: angle between the RGB vectors", "",
             "| method | rooms | median ratio | median abs log2 ratio | worst ratio | median colour error (°) |",
             "|---|---|---|---|---|---|"]
    for name, s in summary.items():
        lines.append(f"| {name} | {s['n']} | {s['median_ratio']:.3f} | {s['median_abs_log2_ratio']:.2f} | "
                     f"{s['worst_ratio']:.3f} | {s['median_colour_error_deg']:.1f} |")
    lines += ["", "| seed | probe HDR ratio | floor falloff ratio | floor source | lights.json |",
              "|---|---|---|---|---|"]
    for row in rows:
        a, b = row.get("probe_hdr"), row.get("floor_falloff")
        kinds = ", ".join(k if how == "seen" else f"{k} ({how})" for k, how in row["lights_json"])
        lines.append(f"| {row['seed']} | {a['ratio']:.3f} | {b['ratio']:.3f} | {b['source']} | {kinds} |" if a and b
                     else f"| {row['seed']} | no lamp found | | | {kinds} |")
    (out / "lamp_intensity.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
