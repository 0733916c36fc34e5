"""Does an object lit by the shot look like the shot? A Lambertian card with the floor's own albedo,
laid on the floor of a ``panocomp synth`` room, composited, against the floor around it.

    python bench/plane_match.py [--seeds 0 1 2 3] [--lights lamp sun] [--cards 6] [--response assumed known]

Each room is rendered (512×256, 24 frames, circle_jitter), made a project and processed as a user
would (tracking, SfM, light stage); cards 0.5 m square are placed at free floor points 1–2.2 m from
the first frame's camera, each with the median true albedo of the floor under it (the generator's
own albedo function), and frame 0 is composited. The ratio is the card's mean linear value (the
codes decoded by the generator's true tone curve) over the median of the floor
ring 0.35–0.6 m around its centre (a ring that straddles light and shade, 90th over 10th
percentile of radiance over albedo above 3, is skipped): 1 is the target (issue 15: within 10 %). Floor points come
from the levelled world through the Sim(3) fitted between ``trajectory_levelled.tum`` and the
ground truth. In a sunlit room a card in the shade of the walls is still lit by the estimated sun
(the local scene knows only the floor plane): those cards are reported apart ("shade") from the
cards in the sun's patch ("sun patch") and in lamp rooms. ``--response``: each room processed with
the camera response assumed (settings.camera_response auto: sRGB) and/or known (set to the
generator's curve, as a user who knows the camera sets it).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, processed_synthetic_room, true_response  # noqa: E402
from render import sim3_from_poses  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
CARD_M, RING_M = 0.5, (0.35, 0.6)
SUNLIT_CODE = 188           # a ring whose median code is above this (sRGB 0.5) is in the sun's patch
MAX_RING_SPREAD = 3.0       # the ring's 90th over 10th percentile of radiance over albedo: one lighting


def write_card(path: Path, size: float) -> Path:
    """A white Lambertian card ``size`` square (its albedo is the object's tint: glTF files made by
    trimesh quantise base colours to 8 bits)."""
    import trimesh
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    mesh = trimesh.creation.box(extents=[size, 0.004 * size / CARD_M, size])
    mesh.visual = TextureVisuals(material=PBRMaterial(baseColorFactor=[255, 255, 255, 255], metallicFactor=0.0,
                                                      roughnessFactor=1.0))
    path.write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
    return path


def one_room(seed: int, light: str, cards: int, tmp: Path, response: str = "assumed") -> list[dict]:
    from panocomp.app.pipeline.composite import Compositor
    from panocomp.engine.geometry import pixel_grid_bearings, read_tum
    from panocomp.engine.project import SceneObject, load_project
    from panocomp.engine.synth import SynthRenderer, make_scene
    from panocomp.engine.video import VideoReader

    room = tmp / f"{light}_{seed}_{response}"
    res, entry, _ = processed_synthetic_room(room, seed, light, frames=24, width=512,
                                             response_known=response == "known")
    if entry is None:
        return [{"seed": seed, "light": light, "response": response, "error": "the light stage gave no result"}]
    curve = true_response(res.scene)
    DECODE = curve.table[:, 0].astype(np.float32)      # the generator's curve is the same for R, G, B
    project = load_project(room)
    ground = json.loads((entry / "ground.json").read_text())
    lev, gt = read_tum(entry / "trajectory_levelled.tum"), read_tum(res.out_dir / "groundtruth.tum")
    s, r, t = sim3_from_poses(lev, gt, len(gt))
    w, h = project.video_info["width"], project.video_info["height"]
    with VideoReader(project.video_path) as reader:
        frame = reader.read(0)
    fy = float(ground["floor_y_levelled"])
    c = lev.centres[0]
    d = pixel_grid_bearings(w, h) @ lev.rotations[0].T
    with np.errstate(divide="ignore", invalid="ignore"):
        hit = np.where(d[..., 1] < -1e-6, (fy - c[1]) / d[..., 1], np.nan)
    floor_lev = c + hit[..., None] * d
    floor_true = floor_lev @ (s * r).T + t
    scene = make_scene(seed, light)
    valid = np.isfinite(floor_true[..., 0])
    albedo = np.full(floor_true.shape, np.nan)
    with SynthRenderer(scene, 64, 1) as sr:
        albedo[valid] = sr.albedo(floor_true[valid] * [1, 0, 1], np.zeros(valid.sum()), np.ones(valid.sum()))
    rng = np.random.default_rng(seed)
    sun = json.loads((res.out_dir / "scene.json").read_text())["light"]
    rows, mpu = [], float(ground.get("metres_per_unit") or 1.0)
    for _ in range(40 * cards):
        if len(rows) >= cards:
            break
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(1.0, 2.2)
        spot = gt.centres[0] + dist * np.array([np.cos(ang), 0.0, np.sin(ang)])
        spot[1] = 0.0
        if scene.distance_to_obstacles((spot + [0.0, 0.4, 0.0])[None])[0] < 0.4:
            continue
        rd = np.linalg.norm((floor_true - spot)[..., [0, 2]], axis=-1)
        under, ring = rd < 0.8 * CARD_M / 2, (rd > RING_M[0]) & (rd < RING_M[1])
        if under.sum() < 10 or ring.sum() < 10:
            continue
        alb = np.median(albedo[under], axis=0)
        card = write_card(room / "card.glb", CARD_M / mpu)
        at = (np.linalg.inv(s * r) @ (spot - t))
        at[1] = fy + 0.002 / mpu
        project.objects = [SceneObject(id="card", name="card", asset=project.store_path(card),
                                       position=at.tolist(), scale=[1.0, 1.0, 1.0], cast_shadows=False)]
        project.objects[0].material.tint = [float(v) for v in alb]
        with Compositor(project) as comp:
            out = comp.composite(0, frame)
            cover = comp.renderer.equirect_layers(comp.frame_scene(0), w, h, plane=False).objects[..., 3]
        inside = cover > 0.999
        ring &= cover <= 0
        if inside.sum() < 10:
            continue
        lit = DECODE[frame[ring]].mean(axis=1) / np.maximum(albedo[ring].mean(axis=1), 1e-3)
        if np.percentile(lit, 90) > MAX_RING_SPREAD * np.percentile(lit, 10):
            continue            # the ring straddles light and shade (a patch's edge): no one floor colour
        card_lin, floor_lin = DECODE[out[inside]].mean(axis=0), np.median(DECODE[frame[ring]], axis=0)
        where = "lamp room"
        if light == "sun":
            where = "sun patch" if float(np.median(frame[ring].mean(axis=1))) > SUNLIT_CODE else "shade"
        ratio = card_lin / np.maximum(floor_lin, 1e-6)
        rows.append({"seed": seed, "light": light, "response": response, "where": where, "spot_m": np.round(spot, 3).tolist(),
                     "albedo": np.round(alb, 4).tolist(), "card_pixels": int(inside.sum()),
                     "card_linear": np.round(card_lin, 4).tolist(), "floor_linear": np.round(floor_lin, 4).tolist(),
                     "ratio_rgb": np.round(ratio, 4).tolist(), "ratio": round(float(np.mean(ratio)), 4),
                     "sun_intensity_true": sun.get("sun_irradiance")})
        print(json.dumps({k: rows[-1][k] for k in ("seed", "light", "response", "where", "ratio", "ratio_rgb")}),
              flush=True)
    return rows


def report(payload: dict) -> str:
    rows = [r for r in payload["rows"] if "ratio" in r]
    lines = ["# A card with the floor's albedo on a synthetic floor, against the floor (issue 15)", "",
             f"Machine: {payload['machine']['cpu']}, {payload['machine']['cores']} cores; "
             f"{payload['machine']['date']}; `{payload['machine']['command']}`.", "",
             "Ratio = the composited card's mean linear value over the floor ring's median (target 1 ± 0.10).", "",
             "| camera response | where | cards | median ratio | worst (farthest from 1) | within ±10 % |",
             "|---|---|---|---|---|---|"]
    for response in ("assumed", "known"):
        for where in ("lamp room", "sun patch", "shade"):
            rs = np.array([r["ratio"] for r in rows if r["where"] == where and r.get("response", "assumed") == response])
            if len(rs):
                worst = rs[np.argmax(np.abs(np.log(rs)))]
                lines.append(f"| {response} | {where} | {len(rs)} | {np.median(rs):.3f} | {worst:.3f} | "
                             f"{int(np.sum(np.abs(rs - 1) <= 0.1))} of {len(rs)} |")
    lines += ["", "| seed | light | response | where | ratio (R, G, B) |", "|---|---|---|---|---|"]
    lines += [f"| {r['seed']} | {r['light']} | {r.get('response', 'assumed')} | {r['where']} | {r['ratio']:.3f} "
              f"({', '.join(f'{v:.2f}' for v in r['ratio_rgb'])}) |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--lights", nargs="+", default=["lamp", "sun"], choices=["lamp", "sun"])
    ap.add_argument("--cards", type=int, default=6)
    ap.add_argument("--response", nargs="+", default=["assumed", "known"], choices=["assumed", "known"])
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for light in args.lights:
                for response in args.response:
                    rows += one_room(seed, light, args.cards, Path(tmp), response)
    payload = {"machine": machine(), "rows": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "plane_match.json").write_text(json.dumps(payload, indent=1))
    (RESULTS / "plane_match.md").write_text(report(payload))
    print(report(payload))


if __name__ == "__main__":
    main()
