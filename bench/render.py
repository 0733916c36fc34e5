"""Compositing benchmark: how exactly an object stays locked to the footage, how fast frames are
composited, and what a real clip looks like with objects in it.

    python bench/render.py lock  [--frames 60 --width 1920 --paths circle tumble --data bench/data]
    python bench/render.py speed [--frames 60 --repeats 3]       # on the circle clip of `lock`
    python bench/render.py real                                   # the real handheld clip
    python bench/render.py report                                 # markdown from the JSONs

Run by hand (minutes on 2 cores). Results go to bench/results/ with the machine, the command and
the date. Lock: ``panocomp synth`` clips made projects and processed; markers are placed at
ground-truth scene points mapped into the levelled world through the Sim(3) between
``trajectory_levelled.tum`` and ``groundtruth.tum`` (rotation from the orientations, scale and
translation from the centres: see ``sim3_from_poses``); each frame's drawn centre (coverage- and
solid-angle-weighted mean bearing of the pixels the marker changes) is measured against the
ground-truth camera's projection of the point (``engine.geometry.bearing_to_pixel``).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
SHARED = ROOT.parent / "shared" / "assets"
HELMET = SHARED / "gltf" / "DamagedHelmet.glb"
REAL_CLIP = SHARED / "video" / "alcatraz_walk_ricoh_640x322.mp4"
LOCK_TARGET_PX = {"median": 0.5, "max": 2.0}
SHEET_FOV_DEG = 50.0          # the contact sheet's perspective views towards the helmet
MARKER_ANGLE = 0.012          # a marker's radius over its nearest camera distance (≈ 3.7 px at 1920)

from common import ensure_sequence, machine  # noqa: E402
from gltf_sphere import write_sphere_glb  # noqa: E402
from render_report import write_report  # noqa: E402


# --------------------------------------------------------------------------------------------
# models and projects


def processed_project(video: Path, root: Path):
    """The project of ``video`` in ``root``, processed (tracking, SfM, light stage); an earlier
    run there is reused. Returns (project, light entry, process seconds or None when reused)."""
    from panocomp.app.pipeline import light_result, run_process
    from panocomp.engine.project import create_project, load_project
    from panocomp.engine.video import probe_video

    if (root / "project.json").is_file():
        project = load_project(root)
        if light_result(project) is not None:
            return project, light_result(project), None
    project = create_project(root, video, video_info=probe_video(video).to_dict(), force=True)
    print(f"processing {root} …", flush=True)
    t = time.perf_counter()
    run_process(project)
    seconds = time.perf_counter() - t
    project = load_project(root)
    return project, light_result(project), seconds


def place(project, name: str, model: Path, position, scale: float, **material):
    """Put ``model`` into the project's scene (in memory) at ``position``, scene units."""
    from panocomp.engine.project import SceneObject

    obj = SceneObject(id=name, name=name, asset=project.store_path(model), position=[float(x) for x in position],
                      scale=[float(scale)] * 3)
    for k, v in material.items():
        setattr(obj.material, k, v)
    project.objects.append(obj)
    return obj


# --------------------------------------------------------------------------------------------
# lock


def mean_bearing(weights: np.ndarray, bearings: np.ndarray, solid: np.ndarray) -> np.ndarray | None:
    """The weighted mean unit bearing of an equirect image's pixels (solid-angle weighted: the
    mean of a disc on the sphere is its centre, wherever it lies, seam and poles included)."""
    w = weights * solid[:, None]
    if not np.any(w > 0):
        return None
    d = np.einsum("hw,hwk->k", w, bearings)
    return d / np.linalg.norm(d)


def pixel_error(a: np.ndarray, b: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """(angle in equator pixels, wrapped pixel distance) between two bearings' equirect points."""
    from panocomp.engine.geometry import angular_distance, bearing_to_pixel

    ua, va = bearing_to_pixel(a, width, height)
    ub, vb = bearing_to_pixel(b, width, height)
    du = (float(ua - ub) + 0.5 * width) % width - 0.5 * width
    return (float(angular_distance(a, b)) * width / (2 * np.pi), math.hypot(du, float(va - vb)))


def marker_points(seq: Path, gt) -> list[tuple[str, np.ndarray, float]]:
    """(label, ground-truth point, nearest camera distance) on the floor, a wall and the ceiling of
    the synthetic room: per surface the sample whose distance to the cameras varies least (so its
    marker keeps about one size), at least 1.2 m from every camera."""
    from panocomp.engine.io import read_ply

    pts, _ = read_ply(seq / "points.ply")
    room = json.loads((seq / "scene.json").read_text())["scene"]["room"]
    lo, hi = np.asarray(room["min"]), np.asarray(room["max"])
    dist = np.linalg.norm(pts[:, None, :] - gt.centres[None, :, :], axis=2)
    near, far = dist.min(1), dist.max(1)
    on_wall = np.minimum(np.abs(pts - lo), np.abs(pts - hi))[:, [0, 2]].min(1) < 1e-3
    surfaces = {"floor": np.abs(pts[:, 1] - lo[1]) < 1e-3, "wall": on_wall & (pts[:, 1] > 0.8) & (pts[:, 1] < 2.0),
                "ceiling": np.abs(pts[:, 1] - hi[1]) < 1e-3}
    out = []
    for label, mask in surfaces.items():
        ok = np.flatnonzero(mask & (near > 1.2))
        if len(ok):
            k = ok[np.argmin(far[ok] / near[ok])]
            out.append((label, pts[k], float(near[k])))
    return out


def sim3_from_poses(lev, gt, n: int) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) with gt ≈ s·R·levelled + t: R from the orientations (the rotation nearest to
    Σ R_gt,i · R_lev,iᵀ), then s and t from the centres by least squares. Centres alone
    (Umeyama) leave the roll about a straight path free — the tumble clip's path is a line."""
    u, _, vt = np.linalg.svd(np.einsum("nij,nkj->ik", gt.rotations[:n], lev.rotations[:n]))
    r = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    a, b = lev.centres[:n] - lev.centres[:n].mean(0), gt.centres[:n] - gt.centres[:n].mean(0)
    s = float(np.sum(b * (a @ r.T)) / np.sum(a * a))
    return s, r, gt.centres[:n].mean(0) - s * r @ lev.centres[:n].mean(0)


def marker_window(marker: dict, centre: np.ndarray) -> float:
    """The angle (radians) around a marker's true bearing where its pixels are looked for: four
    times its angular radius and 0.01 rad more (ten times the target's 2 px at 1920)."""
    return 4.0 * marker["radius_m"] / float(np.linalg.norm(np.asarray(marker["gt_point"]) - centre)) + 0.01


def lock_sequence(seq: Path, frames: int, export: bool) -> dict:
    """Markers at ground-truth points of one synthetic clip, measured in every frame."""
    from panocomp.app.pipeline.composite import Compositor
    from panocomp.engine.geometry import (bearing_to_lonlat, pixel_grid_bearings, read_tum, rotation_angle,
                                          row_solid_angles, umeyama)
    from panocomp.engine.video import VideoReader

    project, entry, process_s = processed_project(seq / "video.mp4", seq / "project")
    lev, gt = read_tum(entry / "trajectory_levelled.tum"), read_tum(seq / "groundtruth.tum")
    n = min(len(lev.centres), len(gt.centres), frames)
    s, r, t = sim3_from_poses(lev, gt, n)                          # gt ≈ s · R · levelled + t
    sim3_rms_mm = float(np.sqrt(np.mean(np.sum((s * lev.centres[:n] @ r.T + t - gt.centres[:n]) ** 2, 1))) * 1e3)
    _, r_centres, _ = umeyama(lev.centres[:n], gt.centres[:n])
    marker = write_sphere_glb(seq / "marker.glb", emissive=(1.0, 1.0, 1.0), base=(0.0, 0.0, 0.0))
    project.objects = []
    markers = []
    for label, p_gt, near in marker_points(seq, gt):
        p_lev = r.T @ (p_gt - t) / s
        place(project, f"marker_{label}", marker, p_lev, MARKER_ANGLE * near / s).cast_shadows = False
        markers.append({"label": label, "gt_point": p_gt.tolist(), "radius_m": MARKER_ANGLE * near,
                        "p_lev": p_lev})
    with VideoReader(seq / "video.mp4") as reader:
        w, h = reader.width, reader.height
        bearings, solid = pixel_grid_bearings(w, h), row_solid_angles(w, h)
        errs = {m["label"]: {"total": [], "total_uv": [], "render": [], "pose": []} for m in markers}
        where = {m["label"]: [] for m in markers}                     # (longitude, latitude) of the truth
        t0 = time.perf_counter()
        with Compositor(project) as comp:
            for i, frame in reader.frames(0, n):
                out = comp.composite(i, frame)
                rgba = comp.renderer.render_equirect(comp.frame_scene(i), w, h)     # the coverage
                changed = np.any(out != frame, axis=2)
                for m in markers:
                    d_gt = gt.rotations[i].T @ (np.asarray(m["gt_point"]) - gt.centres[i])
                    d_est = lev.rotations[i].T @ (m["p_lev"] - lev.centres[i])
                    d_gt, d_est = d_gt / np.linalg.norm(d_gt), d_est / np.linalg.norm(d_est)
                    window = bearings @ d_gt > math.cos(marker_window(m, gt.centres[i]))
                    drawn = mean_bearing(rgba[..., 3] * changed * window, bearings, solid)
                    if drawn is None:
                        raise RuntimeError(f"{seq.name} frame {i}: marker {m['label']} not drawn")
                    where[m["label"]].append(bearing_to_lonlat(d_gt))
                    e = errs[m["label"]]
                    tot, tot_uv = pixel_error(drawn, d_gt, w, h)
                    e["total"].append(tot)
                    e["total_uv"].append(tot_uv)
                    e["render"].append(pixel_error(drawn, d_est, w, h)[0])
                    e["pose"].append(pixel_error(d_est, d_gt, w, h)[0])
        composite_s = time.perf_counter() - t0
    res = {"frames": n, "size": [w, h], "process_s": process_s, "composite_s": composite_s,
           "sim3": {"scale": float(s), "centre_rms_mm": sim3_rms_mm,
                    "rotation_rms_deg": float(np.sqrt(np.mean(np.rad2deg(rotation_angle(
                        np.swapaxes(r @ lev.rotations[:n], 1, 2) @ gt.rotations[:n])) ** 2))),
                    "centres_only_umeyama_off_by_deg": float(np.rad2deg(rotation_angle(r_centres.T @ r)))},
           "markers": {m["label"]: {"gt_point": m["gt_point"], "radius_m": m["radius_m"]} for m in markers}}
    all_tot = np.concatenate([errs[k]["total"] for k in errs])
    res["median_px"], res["max_px"] = float(np.median(all_tot)), float(all_tot.max())
    for label, e in errs.items():
        res["markers"][label].update({f"{k}_{stat}_px": float(fn(v)) for k, v in e.items()
                                      for stat, fn in (("median", np.median), ("max", np.max))})
        res["markers"][label]["per_frame_total_px"] = [round(x, 4) for x in e["total"]]
        lon, lat = np.rad2deg(np.array(where[label], np.float64)).T
        res["markers"][label].update({"latitude_range_deg": [float(lat.min()), float(lat.max())],
                                      "frames_near_seam": int(np.sum(np.abs(lon) > 170.0))})
    if export:
        res["export"] = lock_export(project, seq, markers, gt, n)
    return res


def lock_export(project, seq: Path, markers: list[dict], gt, n: int) -> dict:
    """The same markers measured in the exported H.264 video (`panocomp export`'s path): a
    marker's coverage estimated per pixel from the exported and the source frame."""
    from panocomp.app.pipeline.export import export_video, plan_export
    from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles
    from panocomp.engine.render import decode_footage
    from panocomp.engine.video import VideoReader

    out = seq / "lock_export.mp4"
    result = export_video(project, plan_export(project, out, frames=(0, n - 1)))
    errs = []
    with VideoReader(out) as ex, VideoReader(seq / "video.mp4") as src:
        w, h = src.width, src.height
        bearings, solid = pixel_grid_bearings(w, h), row_solid_angles(w, h)
        for (i, c), (_, b) in zip(ex.frames(0, n), src.frames(0, n)):
            lc, lb = decode_footage(c).sum(2), decode_footage(b).sum(2)
            alpha = np.clip((lc - lb) / np.maximum(3.0 - lb, 1e-3), 0.0, 1.0)
            alpha[alpha < 0.1] = 0.0                                   # the codec's noise
            for m in markers:
                p = np.asarray(m["gt_point"])
                d_gt = gt.rotations[i].T @ (p - gt.centres[i])
                d_gt /= np.linalg.norm(d_gt)
                window = bearings @ d_gt > math.cos(marker_window(m, gt.centres[i]))
                drawn = mean_bearing(alpha * window, bearings, solid)
                errs.append(np.inf if drawn is None else pixel_error(drawn, d_gt, w, h)[0])
    errs = np.array(errs)
    return {"median_px": float(np.median(errs)), "max_px": float(errs.max()), "fps": result.frames_per_second,
            "crf": project.settings.export.crf}


def cmd_lock(args):
    rows = {}
    for name in args.paths:
        seq = ensure_sequence(args.data, name, args.frames, args.width, args.seed)
        print(f"lock on {seq.name} …", flush=True)
        rows[name] = lock_sequence(seq, args.frames, export=not args.no_export)
        print(json.dumps({k: v for k, v in rows[name].items() if k != "markers"}, indent=1), flush=True)
    write_json(f"render_lock_{args.width}x{args.frames}.json", {"machine": machine(), "gl": gl_info(),
                                                                 "target_px": LOCK_TARGET_PX, "rows": rows}, merge=True)


# --------------------------------------------------------------------------------------------
# speed


def gl_info() -> dict:
    """The OpenGL renderer the benchmark ran on (llvmpipe: Mesa's CPU rasteriser)."""
    from panocomp.engine.gl_context import create_context

    ctx = create_context()
    try:
        return {k: ctx.info.get(k) for k in ("GL_RENDERER", "GL_VENDOR", "GL_VERSION")}
    finally:
        ctx.release()


def shadow_pass_present() -> bool:
    """Whether engine.render has a shadow pass yet (a module or a public name about shadows)."""
    import panocomp.engine.render as render

    files = Path(render.__file__).parent.glob("*.py")
    return any("shadow" in f.stem for f in files) or any("shadow" in n.lower() for n in render.__all__)


def camera_height(project) -> float:
    """The camera's median height over the ground plane, scene units."""
    from panocomp.app.pipeline.scene_edit import scene_world

    world = scene_world(project)
    if world is None or world.floor_y is None:
        raise SystemExit(f"{project.root}: the light stage found no ground plane")
    return float(np.median(world.trajectory.centres[:, 1]) - world.floor_y)


def add_on_ground(project, model: Path, size: float, pixel, frame: int, name: str):
    """``scene_edit.add_object`` on the ground under ``pixel`` of ``frame``, scaled so the model's
    largest extent is ``size`` scene units."""
    from panocomp.app.pipeline.scene_edit import add_object, scene_world
    from panocomp.engine.gltf import load_gltf

    lo, hi = load_gltf(model).bounds()
    mpu = scene_world(project).metres_per_unit or 1.0               # add_object takes user units
    scale = size / float(np.max(np.asarray(hi) - np.asarray(lo))) * mpu
    return add_object(project, model, on_ground=True, pixel=tuple(map(float, pixel)), frame=frame, scale=scale,
                      name=name).obj


def speed_scene(project, data: Path) -> list[str]:
    """DamagedHelmet and a mirror sphere (material override metallic 1, roughness 0) on the floor
    ahead of frame 0. Returns the objects' names."""
    w, h = project.video_info["width"], project.video_info["height"]
    cam_h = camera_height(project)
    sphere = write_sphere_glb(data / "sphere.glb")
    project.objects = []
    add_on_ground(project, HELMET, 0.3 * cam_h, (0.47 * w, 0.72 * h), 0, "helmet")
    mirror = add_on_ground(project, sphere, 0.2 * cam_h, (0.53 * w, 0.72 * h), 0, "mirror")
    mirror.material.metallic, mirror.material.roughness = 1.0, 0.0
    return [o.name for o in project.objects]


def ensure_sun(project):
    """The project with a sun among its key lights: when the light stage found none, one is added
    as a user adds it in the lighting panel (``light_edit.new_light``: 45° up, forward) and the
    light stage rerun. Returns (project, light entry)."""
    from panocomp.app.pipeline import light_result, run_light
    from panocomp.app.pipeline.light_edit import new_light
    from panocomp.engine.project import load_project, save_project

    entry = light_result(project)
    lights = json.loads((entry / "lights.json").read_text()).get("lights", [])
    if any(lt.get("kind", "sun") == "sun" for lt in lights):
        return project, entry
    project.settings.lights = [dict(lt) for lt in lights] + [new_light(lights)]
    save_project(project)
    run_light(project)
    project = load_project(project.root)
    return project, light_result(project)


def median_fps(fn, frames: int, repeats: int, counters=None) -> dict:
    """Frames per second of ``fn()`` (which handles ``frames`` frames): median of ``repeats``; with
    the renderer's ``counters``, the passes one run drew and skipped, per frame."""
    from dataclasses import asdict

    times, cpu = [], []
    for _ in range(repeats):
        before = asdict(counters) if counters is not None else {}
        t, c = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    row = {"fps": frames / float(np.median(times)), "seconds": [round(x, 3) for x in times],
           "cpu_seconds": [round(x, 3) for x in cpu]}      # all threads (llvmpipe's, x264's): steadier under load
    if counters is not None:
        row["passes_per_frame"] = {k: round((v - before[k]) / frames, 3) for k, v in asdict(counters).items()}
    return row


def toward(trajectory, frame: int, point: np.ndarray) -> tuple[float, float]:
    """(yaw, pitch) radians of a world point seen from frame ``frame``'s camera."""
    d = trajectory.rotations[frame].T @ (point - trajectory.centres[frame])
    return math.atan2(d[0], -d[2]), math.asin(d[1] / np.linalg.norm(d))


def cmd_speed(args):
    import tempfile

    from panocomp.app.pipeline.composite import Compositor, View
    from panocomp.app.pipeline.export import export_video, plan_export
    from panocomp.engine.project import Keyframe
    from panocomp.engine.video import VideoReader, VideoWriter

    if not HELMET.is_file():
        print(f"{HELMET} is missing: speed skipped")
        return
    seq = ensure_sequence(args.data, "circle", args.frames, args.width, args.seed)
    project, entry, _ = processed_project(seq / "video.mp4", seq / "project")
    project, entry = ensure_sun(project)                 # the scene: a sun shadow too
    video, n, reps = seq / "video.mp4", args.frames, args.repeats
    names = speed_scene(project, args.data)
    crf = project.settings.export.crf
    rows = {}
    k = min(n, args.memory_frames)
    with VideoReader(video) as r:
        frames = [f for _, f in r.frames(0, k)]
    t = time.perf_counter()
    comp = Compositor(project)
    setup_s = time.perf_counter() - t
    with comp, tempfile.TemporaryDirectory(dir=args.data) as tmp:
        out = Path(tmp) / "out.mp4"
        helmet_at = np.asarray(project.objects[0].position)

        def decode_only():
            with VideoReader(video) as r:
                for _ in r.frames(0, n):
                    pass

        def decode_encode():
            with VideoReader(video) as r, VideoWriter(out, r.width, r.height, r.fps, crf=crf) as wr:
                for _, f in r.frames(0, n):
                    wr.write(f)

        def export():
            export_video(project, plan_export(project, out, frames=(0, n - 1)), compositor=comp)

        def equirect():
            for i, f in enumerate(frames):
                comp.composite(i, f)

        def perspective(away: bool, samples=None, size=(1280, 720)):
            for i, f in enumerate(frames):
                yaw, pitch = toward(comp.trajectory, i, helmet_at)
                comp.composite(i, f, View("perspective", size, yaw + (math.pi if away else 0.0),
                                          -pitch if away else pitch, math.radians(70.0), samples=samples))

        def moving(step: float):
            """The helmet keyed to slide ``step`` scene units a frame: its shadow map is redrawn."""
            obj = project.objects[0]
            end = helmet_at + np.array([step * k, 0.0, 0.0])
            obj.keyframes = [Keyframe(time=0.0, position=helmet_at.tolist()),
                             Keyframe(time=k / comp.fps, position=end.tolist())] if step else []

        c = comp.renderer.counters
        equirect()                                                       # warm: shaders, probe textures
        rows["decode"] = median_fps(decode_only, n, reps)
        rows["decode_encode_floor"] = median_fps(decode_encode, n, reps)
        rows["export_equirect"] = median_fps(export, n, reps, c)
        rows["composite_equirect"] = median_fps(equirect, k, reps, c)
        moving(1e-3 * camera_height(project))
        rows["composite_equirect_moving"] = median_fps(equirect, k, reps, c)
        moving(0.0)
        rows["perspective_1280x720"] = median_fps(lambda: perspective(False), k, reps, c)
        rows["perspective_1280x720_no_msaa"] = median_fps(lambda: perspective(False, samples=0), k, reps, c)
        # what the editor draws for a 1280×720 view while it moves or plays (viewport.INTERACTIVE_SCALE)
        rows["perspective_1280x720_interactive"] = median_fps(
            lambda: perspective(False, samples=0, size=(640, 360)), k, reps, c)
        rows["perspective_1280x720_objects_behind"] = median_fps(lambda: perspective(True), k, reps, c)
        comp.renderer.skips = False           # every face drawn whole, every pixel composited, no culling
        try:
            rows["composite_equirect_all_faces"] = median_fps(equirect, k, reps, c)
            rows["perspective_1280x720_objects_behind_unculled"] = median_fps(lambda: perspective(True), k, reps, c)
        finally:
            comp.renderer.skips = True
        ground, comp.ground_y = comp.ground_y, None
        rows["composite_equirect_no_plane"] = median_fps(equirect, k, reps, c)
        comp.ground_y = ground
        objects, comp.objects = comp.objects, []
        rows["export_equirect_no_objects"] = median_fps(export, n, reps, c)
        rows["composite_equirect_no_objects"] = median_fps(equirect, k, reps, c)
        comp.objects = objects
    lights = [lt.get("kind", "sun") for lt in json.loads((entry / "lights.json").read_text()).get("lights", [])]
    payload = {"machine": machine(), "gl": gl_info(), "video": seq.name, "size": [args.width, args.width // 2],
               "frames": n, "memory_frames": k, "repeats": reps, "objects": names, "key_lights": lights,
               "shadow_pass": shadow_pass_present(), "crf": crf, "compositor_setup_s": setup_s, "rows": rows}
    for key in ("export_equirect", "export_equirect_no_objects"):
        rows[key]["time_over_floor"] = rows["decode_encode_floor"]["fps"] / rows[key]["fps"]
        rows[key]["cpu_over_floor"] = (float(np.median(rows[key]["cpu_seconds"]))
                                       / float(np.median(rows["decode_encode_floor"]["cpu_seconds"])))
    print(json.dumps(payload, indent=1), flush=True)
    write_json(f"render_speed_{args.width}x{args.frames}.json", payload)


# --------------------------------------------------------------------------------------------
# real footage


def walk_placement(project, cam_h: float) -> list[tuple[np.ndarray, int]]:
    """Two floor points beside the path where the camera is halfway through the clip (0.6 and
    1.0 camera heights to its left), each with the frame from which it is about 2.5 camera
    heights away (the frame whose pixel ray drops the object onto it)."""
    from panocomp.app.pipeline.scene_edit import scene_world

    world = scene_world(project)
    c = world.trajectory.centres
    mid = len(c) // 2
    ahead = c[min(mid + 5, len(c) - 1)] - c[max(mid - 5, 0)]
    ahead[1] = 0.0
    ahead /= np.linalg.norm(ahead)
    left = np.cross([0.0, 1.0, 0.0], ahead)
    out = []
    for side in (0.6, 1.0):
        p = np.array([c[mid, 0], world.floor_y, c[mid, 2]]) + side * cam_h * left
        before = np.linalg.norm(c[:mid] - p, axis=1)
        out.append((p, int(np.argmin(np.abs(before - 2.5 * cam_h)))))
    return out


def pass_by_frames(traj, point: np.ndarray, cam_h: float) -> list[int]:
    """Six frames across the clip that show walking past ``point``: the first, 6 and 3 camera
    heights before it, the nearest, 3 heights after, the last."""
    d = np.linalg.norm(traj.centres - point, axis=1)
    k = int(np.argmin(d))
    before = lambda x: int(np.argmin(np.abs(d[:k + 1] - x * cam_h)))        # noqa: E731
    after = k + int(np.argmin(np.abs(d[k:] - 3.0 * cam_h)))
    return [0, before(6.0), before(3.0), k, after, len(d) - 1]


def contact_sheet(rows: list[tuple[int, np.ndarray, np.ndarray]], path: Path) -> Path:
    """Rows of (frame, equirect, perspective) side by side, the frame number written on each."""
    import cv2

    h = max(max(e.shape[0], p.shape[0]) for _, e, p in rows)
    lines = []
    for frame, eq, per in rows:
        line = np.zeros((h, eq.shape[1] + 4 + per.shape[1], 3), np.uint8)
        line[:eq.shape[0], :eq.shape[1]] = eq
        line[:per.shape[0], eq.shape[1] + 4:] = per
        cv2.putText(line, f"frame {frame}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 0), 2)
        lines += [line, np.zeros((4, line.shape[1], 3), np.uint8)]
    sheet = np.concatenate(lines[:-1])
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet[..., ::-1])
    return path


def cmd_real(args):
    from panocomp.app.pipeline.composite import Compositor, View
    from panocomp.app.pipeline.export import export_video, plan_export
    from panocomp.app.pipeline.scene_edit import scene_world
    from panocomp.engine.geometry import bearing_to_pixel
    from panocomp.engine.project import save_project
    from panocomp.engine.video import VideoReader

    for need in (REAL_CLIP, HELMET):
        if not need.is_file():
            print(f"{need} is missing: real skipped")
            return
    project, entry, process_s = processed_project(REAL_CLIP, args.data / "real" / "project")
    w, h = project.video_info["width"], project.video_info["height"]
    cam_h = camera_height(project)
    sphere = write_sphere_glb(args.data / "real" / "sphere.glb")
    traj = scene_world(project).trajectory
    project.objects = []
    for (p, frame), (model, size, name) in zip(walk_placement(project, cam_h),
                                               ((HELMET, 0.3 * cam_h, "helmet"), (sphere, 0.2 * cam_h, "mirror"))):
        d = traj.rotations[frame].T @ (p - traj.centres[frame])
        u, v = bearing_to_pixel(d, w, h)
        add_on_ground(project, model, size, (float(u), float(v)), frame, name)
    project.objects[1].material.metallic, project.objects[1].material.roughness = 1.0, 0.0
    save_project(project)
    out = args.data / "real" / "alcatraz_composite.mp4"
    earlier = RESULTS / "render_real_alcatraz.json"
    if args.reuse and out.is_file() and earlier.is_file():    # the same placement, exported before
        doc = json.loads(earlier.read_text())
        n, audio = doc["frames"], doc["audio_kept"]
        seconds = doc.get("export_s") or n / doc["export_fps"]
    else:
        result = export_video(project, plan_export(project, out))
        n, audio, seconds = result.frames, result.audio, result.seconds
    picks = pass_by_frames(traj, np.asarray(project.objects[0].position), cam_h)
    rows = []
    helmet_at = np.asarray(project.objects[0].position)
    with VideoReader(out) as exported, VideoReader(REAL_CLIP) as src, Compositor(project) as comp:
        for i in picks:
            yaw, pitch = toward(comp.trajectory, int(i), helmet_at)
            per = comp.composite(int(i), src.read(int(i)), View("perspective", (480, h), yaw, pitch,
                                                                 math.radians(SHEET_FOV_DEG)))
            rows.append((int(i), exported.read(int(i)), per))
    sheet = contact_sheet(rows, RESULTS / "alcatraz_composite.png")
    distance = np.linalg.norm(traj.centres[picks] - np.asarray(project.objects[0].position), axis=1) / cam_h
    ground = json.loads((entry / "ground.json").read_text())
    lights = json.loads((entry / "lights.json").read_text()).get("lights", [])
    payload = {"machine": machine(), "gl": gl_info(), "video": REAL_CLIP.name, "size": [w, h], "frames": n,
               "process_s": process_s, "export_s": seconds, "export_fps": n / seconds, "audio_kept": audio,
               "camera_height_units": cam_h, "metres_per_unit": ground.get("metres_per_unit"),
               "key_lights": [{k: lt.get(k) for k in ("kind", "direction", "position")} for lt in lights],
               "shadow_pass": shadow_pass_present(), "sheet_frames": picks,
               "sheet_helmet_distance_camera_heights": [round(float(x), 2) for x in distance], "sheet": sheet.name,
               "objects": [{"name": o.name, "position": o.position, "scale": o.scale[0]} for o in project.objects]}
    print(json.dumps(payload, indent=1), flush=True)
    write_json("render_real_alcatraz.json", payload)


# --------------------------------------------------------------------------------------------
# results


def write_json(name: str, payload: dict, merge: bool = False) -> Path:
    """Write a result file; ``merge`` keeps an earlier run's rows for what was not run this time."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / name
    if merge and path.is_file():
        payload["rows"] = {**json.loads(path.read_text()).get("rows", {}), **payload["rows"]}
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=["lock", "speed", "real", "report"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--width", type=int, default=1920, help="the synthetic clips' equirect width")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--paths", nargs="+", default=["circle", "tumble"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--memory-frames", type=int, default=30, help="speed: frames held decoded in memory")
    ap.add_argument("--no-export", action="store_true", help="lock: measure the composited frames only")
    ap.add_argument("--reuse", action="store_true", help="real: keep an earlier export of the same placement")
    ap.add_argument("--data", type=Path, default=ROOT / "bench" / "data")
    args = ap.parse_args()
    {"lock": cmd_lock, "speed": cmd_speed, "real": cmd_real, "report": lambda _: write_report(RESULTS)}[args.command](args)


if __name__ == "__main__":
    main()
