"""Benchmark: the key light of synthetic sun rooms, where the sun shines in through a window.

For each seed a sun-lit room (``panocomp synth --light sun``, 40 frames, 640×320) is made into a
project and processed (tracking and SfM included). Reported per room: how many frames have the
sun in view through the window (from the ground truth), what ``lights.json`` holds first and how
it was found, and its direction error against the renderer's sun, after rotating the levelled
world onto the scene's (the rotation that best maps the stabilising rotations onto the true
camera rotations). Run by hand: ``python bench/sun_rooms.py [--seeds …]``; results go to
bench/results/.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import machine, processed_synthetic_room, run_rooms  # noqa: E402

DEFAULT_SEEDS = list(range(320, 390))
DEVELOPED_ON = set(range(11, 29)) | set(range(300, 380))   # rooms looked into while tuning lighting.sun_patch


def frames_with_sun_in_view(scene: dict, centres: np.ndarray) -> int:
    """Frames whose camera sees the sun through the window (boxes ignored)."""
    win, sun = scene["scene"]["window"], np.asarray(scene["light"]["sun_direction"], np.float64)
    ax, hax = {"x": 0, "z": 2}[win["axis"]], {"x": 0, "z": 2}[win["h_axis"]]
    if abs(sun[ax]) < 1e-9:
        return 0
    t = (win["plane"] - centres[:, ax]) / sun[ax]
    p = centres + t[:, None] * sun
    inside = ((t > 0) & (p[:, hax] >= win["h_range"][0]) & (p[:, hax] <= win["h_range"][1])
              & (p[:, 1] >= win["y_range"][0]) & (p[:, 1] <= win["y_range"][1]))
    return int(inside.sum())


def one_room(seed: int, tmp: Path) -> dict:
    from panocomp.engine.geometry import angular_distance, read_tum
    from panocomp.engine.io import load_npz

    root = tmp / f"room{seed}"
    res, entry, process_s = processed_synthetic_room(root, seed, "sun", frames=40, width=640)
    gt = read_tum(root / "footage" / "groundtruth.tum")
    row = {"seed": seed, "process_s": round(process_s, 1),
           "frames_with_sun_in_view": frames_with_sun_in_view(res.scene, gt.centres),
           "sun_elevation_deg": float(res.scene["light"]["sun_elevation_deg"])}
    lights = json.loads((entry / "lights.json").read_text())["lights"]
    if not lights:
        return {**row, "found": None}
    stab = load_npz(entry / "stabilisation.npz")["rotations"]
    u, _, vt = np.linalg.svd(np.einsum("nij,nkj->ik", gt.rotations, stab))
    to_scene = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    first = lights[0]
    err = float(np.degrees(angular_distance(to_scene @ np.asarray(first["direction"]),
                                            np.asarray(res.scene["light"]["sun_direction"]))))
    return {**row, "found": first["kind"], "found_by": first.get("found_by", "the sun itself, in view"),
            "error_deg": err}


def summarise(rows: list[dict]) -> dict:
    suns = [r for r in rows if r.get("found") == "sun"]
    errs = np.array([r["error_deg"] for r in suns]) if suns else np.zeros(0)
    return {"rooms": len(rows), "sun_found": len(suns),
            "median_error_deg": float(np.median(errs)) if len(errs) else None,
            "max_error_deg": float(np.max(errs)) if len(errs) else None,
            "share_within_5deg": float(np.mean(errs <= 5.0)) if len(errs) else None}


def summary_line(label: str, s: dict) -> str:
    med = s["median_error_deg"]
    return (f"- {label}: sun found in {s['sun_found']} of {s['rooms']} rooms"
            + (f"; direction error median {med:.1f}°, max {s['max_error_deg']:.1f}°, "
               f"{s['share_within_5deg']:.0%} within 5°" if med is not None else ""))


def main(argv=None) -> int:
    rows, out = run_rooms(__doc__, one_room, DEFAULT_SEEDS, argv)
    for r in rows:
        r["developed_on"] = r["seed"] in DEVELOPED_ON
    summary = summarise(rows)
    fresh = summarise([r for r in rows if not r["developed_on"]])
    doc = {"machine": machine(), "rows": rows, "summary": summary, "summary_fresh": fresh}
    (out / "sun_rooms.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# Key light of synthetic sun rooms", "",
             f"- machine: {doc['machine']['cpu']}, {doc['machine']['cores']} cores; "
             f"{doc['machine']['date']}; `{doc['machine']['command']}`",
             summary_line("all rooms", summary),
             summary_line("rooms not looked into while developing", fresh), "",
             "| seed | developed on | sun elevation (°) | frames with the sun in view | first light | found by | error (°) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        e = f"{r['error_deg']:.1f}" if "error_deg" in r else ""
        lines.append(f"| {r['seed']} | {'yes' if r['developed_on'] else ''} | {r['sun_elevation_deg']:.1f} | "
                     f"{r['frames_with_sun_in_view']} | {r.get('found') or 'none'} | {r.get('found_by', '')} | {e} |")
    (out / "sun_rooms.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
