"""SfM benchmark: panocomp vs pycolmap on synthetic 360° videos with exact ground truth.

    python bench/sfm.py run   [--frames 300 --width 1920 --data bench/data]   # table of every path
    python bench/sfm.py colmap [--step 3]                                      # the peer, same videos
    python bench/sfm.py sweep  [--frames 150]                                  # time vs error, Pareto PNG
    python bench/sfm.py real                                                   # the real handheld clip
    python bench/sfm.py report                                                 # markdown from the JSONs
    python bench/sfm_speed.py --old-tree /tmp/wt/sfm [--reps 3] [--seeds]      # old vs new track stage

Run by hand (it takes tens of minutes on 2 cores). Results go to bench/results/ with the machine,
the command and the date. Errors are measured after a Sim(3) Umeyama alignment of the camera
centres; rotation errors after the same alignment and one constant camera-frame correction (so a
peer with another camera-axis convention is measured fairly; ours should need the identity).
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import ensure_sequence, machine  # noqa: E402

from panocomp.engine.geometry import read_tum, rotation_angle, umeyama  # noqa: E402

PATHS = ["line", "line_jitter", "circle", "circle_jitter", "tum", "tumble"]
PAPER_MM = {"line": 5.4, "line_jitter": 4.0, "circle": 8.6, "circle_jitter": 18.9, "tum": 2.9}
RESULTS = ROOT / "bench" / "results"


def _proj_so3(m):
    u, _, vt = np.linalg.svd(m)
    return u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt


def evaluate(gt, frame_ids, centres, rotations) -> dict:
    """Position (mm, % of path) and rotation (deg) errors after Sim(3) alignment."""
    g_c = gt.centres[frame_ids]
    s, r, t = umeyama(centres, g_c)
    aligned = s * centres @ r.T + t
    err = np.linalg.norm(aligned - g_c, axis=1)
    length = gt.path_length()
    # rotations: align by the orientations themselves (positions cannot fix the roll about a
    # straight path), with one constant camera-frame correction k for a peer's axis convention
    rg = gt.rotations[frame_ids]
    a = r
    k = _proj_so3(np.einsum("nji,njk->ik", a @ rotations, rg))
    for _ in range(20):
        a = _proj_so3(np.einsum("nij,nkj->ik", rg, rotations @ k))       # Σ R_gt (R k)ᵀ
        k = _proj_so3(np.einsum("nji,njk->ik", a @ rotations, rg))       # Σ (a R)ᵀ R_gt
    rerr = np.rad2deg(rotation_angle(np.swapaxes(a @ rotations @ k, 1, 2) @ rg))
    q = max(1, len(err) // 10)          # the loop's ends (first and last 10 %) against its middle
    mid = slice(len(err) // 2 - q // 2, len(err) // 2 - q // 2 + q)
    return {"pos_mean_mm": float(err.mean() * 1e3), "pos_std_mm": float(err.std() * 1e3),
            "ends_mm": float(np.mean(np.r_[err[:q], err[-q:]]) * 1e3), "middle_mm": float(err[mid].mean() * 1e3),
            "pos_mean_pct": float(100 * err.mean() / length) if length > 0 else None,
            "rot_mean_deg": float(rerr.mean()), "rot_max_deg": float(rerr.max()),
            "frame_fix_deg": float(np.rad2deg(rotation_angle(k))), "path_m": float(length)}


def decode_floor(video: Path, size=None) -> float:
    """Seconds to merely decode every frame to an RGB array (at ``size``, default the video's)."""
    from panocomp.engine.video import VideoReader

    t = time.perf_counter()
    with VideoReader(video, size=size) as reader:
        for _ in reader.frames():
            pass
    return time.perf_counter() - t


_FLOORS: dict = {}


def _floor(video: Path, size=None) -> float:
    """decode_floor, measured once per video and size in this process (informational)."""
    key = (str(video), size)
    if key not in _FLOORS:
        _FLOORS[key] = decode_floor(video, size)
    return _FLOORS[key]


def run_ours(seq: Path, out: Path, working_width=None, features=None, parallax=None, dense=None,
             reuse: bool = False, loop: bool | None = None, keyframe_points: bool | None = None,
             full_res: bool | None = None, split_rounds: int | None = None, bundle: dict | None = None,
             tracking: dict | None = None) -> dict:
    """Track ``seq``'s video into ``out`` and score it; ``reuse``: score a finished earlier run
    in ``out`` (its report's own wall time) instead of running again."""
    from panocomp.sfm.params import TrackOptions
    from panocomp.sfm.pipeline import track_video, working_size
    from panocomp.engine.video import probe_video

    opts = TrackOptions()
    if working_width is not None:
        opts.working_width = working_width
    if features is not None:
        opts.tracking.max_features = features
    if parallax is not None:
        opts.sfm.keyframes.min_parallax_deg = parallax
    if dense is not None:
        opts.sfm.bundle.dense_step = dense
    if loop is not None:      # loop closure and re-acquisition after breaks
        opts.sfm.loop.enabled = loop
        opts.tracking.reacquire = loop
    if keyframe_points is not None:
        opts.sfm.keyframe_points = keyframe_points
    if full_res is not None:
        opts.tracking.full_res = full_res
    if split_rounds is not None:
        opts.sfm.bundle.split_rounds = split_rounds
    for key, value in (bundle or {}).items():   # any other sfm.bundle parameter
        setattr(opts.sfm.bundle, key, value)
    for key, value in (tracking or {}).items():  # any other tracking parameter
        setattr(opts.tracking, key, value)
    video = seq / "video.mp4"
    info = probe_video(video)
    if reuse and (out / "report.json").is_file():
        report = json.loads((out / "report.json").read_text())
        traj = read_tum(out / "trajectory.tum")
        cams = json.loads((out / "cameras.json").read_text())
        wall = report["timings_s"]["total_s"]
        registered = cams["frames"] - len(cams["unregistered_frames"])
        centres, rotations = traj.centres, traj.rotations
    else:
        t = time.perf_counter()
        rec = track_video(video, out, opts)
        wall = time.perf_counter() - t
        report = rec.report
        registered = int(rec.registered.sum())
        centres, rotations = rec.trajectory.centres, rec.trajectory.rotations
    gt = read_tum(seq / "groundtruth.tum")
    frames = np.arange(len(centres))
    res = evaluate(gt, frames, centres, rotations)
    size = working_size(info.width, info.height, opts.working_width)
    res.update({"registered": registered, "frames": len(frames), "wall_s": wall,
                "stages_s": report["timings_s"], "decode_floor_s": _floor(video, size),
                "decode_full_s": decode_floor(video),   # every run: side by side with its own time
                "reproj_median_px": report["reprojection_error_px"]["median"],
                "points": report["points"], "loop_closure": {k: v for k, v in report.get("loop_closure", {}).items()
                                                             if k != "loop_closures"},
                "breaks": report.get("breaks"), "tracking_breaks": report.get("tracking_breaks"),
                "working_size": list(size)})
    # the floor: merely decoding the same video, at its own size (what the target is stated against)
    res["ratio_to_decode"] = wall / res["decode_full_s"]
    return res


def run_colmap(seq: Path, out: Path, step: int) -> dict:
    import cv2
    from pycolmap import panorama

    from panocomp.engine.video import VideoReader

    images = out / "images"
    if out.exists():
        shutil.rmtree(out)
    images.mkdir(parents=True)
    t0 = time.perf_counter()
    with VideoReader(seq / "video.mp4") as reader:
        ids = list(range(0, reader.frame_count, step))
        for i, frame in reader.frames(0, None, step):
            cv2.imwrite(str(images / f"{i:06d}.jpg"), frame[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    t1 = time.perf_counter()
    opts = panorama.PanoramaReconstructionOptions(render_type=panorama.PanoRenderType.SPHERICAL,
                                                  use_gpu=False, show_progress=False)
    recs = panorama.reconstruct(images, out, opts)
    wall = time.perf_counter() - t1
    res = evaluate_colmap(seq, recs, len(ids))
    res.update({"wall_s": wall, "extract_s": t1 - t0, "per_frame_s": wall / len(ids), "step": step})
    (out / "timing.json").write_text(json.dumps({k: res[k] for k in ("wall_s", "extract_s", "per_frame_s", "step")}))
    return res


def evaluate_colmap(seq: Path, recs, n_images: int) -> dict:
    """Errors of pycolmap's largest model against the ground truth (frame = image file name)."""
    if not recs:
        return {"registered": 0, "frames": n_images, "error": "no reconstruction"}
    best = max(recs.values(), key=lambda r: r.num_reg_images())
    frame_ids, centres, rots = [], [], []
    for img in best.images.values():
        if not img.has_pose:
            continue
        cfw = img.cam_from_world()
        r_wc = cfw.rotation.matrix().T
        frame_ids.append(int(Path(img.name).stem))
        centres.append(-r_wc @ cfw.translation)
        rots.append(r_wc)
    order = np.argsort(frame_ids)
    frame_ids = np.array(frame_ids)[order]
    gt = read_tum(seq / "groundtruth.tum")
    res = evaluate(gt, frame_ids, np.array(centres)[order], np.array(rots)[order])
    res.update({"registered": int(len(frame_ids)), "frames": n_images})
    return res


def cmd_reeval_colmap(args):
    """Re-measure saved pycolmap models (after a change of the evaluation only)."""
    import pycolmap

    path = RESULTS / f"sfm_colmap_{args.width}x{args.frames}.json"
    payload = json.loads(path.read_text())
    for name, row in payload["rows"].items():
        seq = ensure_sequence(args.data, name, args.frames, args.width, args.seed)
        sparse = seq / "colmap" / "sparse"
        recs = {int(d.name): pycolmap.Reconstruction(str(d)) for d in sorted(sparse.iterdir()) if d.is_dir()}
        new = evaluate_colmap(seq, recs, row["frames"])
        row.update(new)
    write_json(path.name, payload)


def write_json(name: str, payload: dict, merge: bool = False) -> Path:
    """Write a result file; ``merge`` keeps rows of earlier runs for paths not run this time."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / name
    if merge and path.is_file():
        old = json.loads(path.read_text())
        payload["rows"] = {**old.get("rows", {}), **payload["rows"]}
        payload.setdefault("earlier_runs", old.get("earlier_runs", []))
        payload["earlier_runs"].append(old.get("machine"))
    path.write_text(json.dumps(payload, indent=2))
    print(f"wrote {path}")
    return path


VARIANTS = {  # row-name suffix: TrackOptions changes (issue 18's additions against the defaults)
    "": {},
    "before_issue18": {"loop": False, "keyframe_points": False, "working_width": 512, "split_rounds": 3},
    "full_res": {"full_res": True},
}


def cmd_run(args):
    rows = {}
    for name in args.paths:
        seq = ensure_sequence(args.data, name, args.frames, args.width, args.seed)
        for variant in args.variants:
            label = f"{name}_{variant}" if variant else name
            print(f"panocomp on {seq.name} ({variant or 'defaults'}) …", flush=True)
            v = VARIANTS[variant]
            rows[label] = run_ours(seq, seq / f"ours_{variant or 'default'}", v.get("working_width"), loop=v.get("loop"),
                                   keyframe_points=v.get("keyframe_points"), full_res=v.get("full_res"),
                                   split_rounds=v.get("split_rounds"))
            print(json.dumps(rows[label], indent=1), flush=True)
            write_json(f"sfm_ours_{args.width}x{args.frames}.json", {"machine": machine(), "rows": dict(rows)},
                       merge=True)


def cmd_colmap(args):
    rows = {}
    for name in args.paths:
        seq = ensure_sequence(args.data, name, args.frames, args.width, args.seed)
        print(f"pycolmap on {seq.name} (every {args.step}th frame) …", flush=True)
        rows[name] = run_colmap(seq, seq / "colmap", args.step)
        print(json.dumps(rows[name], indent=1), flush=True)
    write_json(f"sfm_colmap_{args.width}x{args.frames}.json", {"machine": machine(), "rows": rows}, merge=True)


SWEEP = [  # (working_width, features at 1024 px wide, keyframe parallax °, dense step)
    (512, 800, 2.5, 0), (640, 1000, 2.5, 0), (768, 1000, 2.5, 0), (768, 1500, 2.5, 0),
    (1024, 1500, 2.5, 0), (768, 1000, 1.5, 0), (768, 1000, 2.5, 3),
]


def cmd_sweep(args):
    rows = []
    name_out = f"sfm_sweep_{args.width}x{args.frames}.json"
    for name in args.paths:
        seq = ensure_sequence(args.data, name, args.frames, args.width, args.seed)
        for ww, feat, par, dense in SWEEP:
            label = f"w{ww}_f{feat}_p{par}_d{dense}"
            print(f"sweep {name} {label} …", flush=True)
            r = run_ours(seq, seq / f"sweep_{label}", ww, feat, par, dense, reuse=args.reuse)
            r.update({"sequence": name, "working_width": ww, "features": feat, "parallax": par,
                      "dense_step": dense})
            rows.append(r)
            write_json(name_out, {"machine": machine(), "rows": rows})   # kept as it grows
    plot_sweep(rows, RESULTS / f"sfm_pareto_{args.width}x{args.frames}.png")


def plot_sweep(rows, path: Path):
    """Error against time as a multiple of merely decoding, per sequence, with each one's Pareto
    front, the issue's targets (≤ 1 mm, ≤ 6× decode) and the default configuration ringed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from panocomp.sfm.params import DEFAULT_WORKING_WIDTH, TrackingParams

    default = (DEFAULT_WORKING_WIDTH, TrackingParams().max_features)
    fig, ax = plt.subplots(figsize=(8, 5))
    for name in sorted({r["sequence"] for r in rows}):
        rr = [r for r in rows if r["sequence"] == name]
        x = [r["ratio_to_decode"] for r in rr]
        y = [r["pos_mean_mm"] for r in rr]
        sc = ax.scatter(x, y, label=name, s=18)
        for r, xi, yi in zip(rr, x, y):
            ax.annotate(f"{r['working_width']}/{r['features']}/{r['parallax']}/{r['dense_step']}",
                        (xi, yi), fontsize=5, alpha=0.8)
            if ((r["working_width"], r["features"]) == default and r["dense_step"] == 0
                    and r["parallax"] == 2.5):
                ax.scatter([xi], [yi], s=90, facecolors="none", edgecolors=sc.get_facecolor()[0], lw=1.5)
        pts = sorted(zip(x, y))
        front, best = [], np.inf
        for xi, yi in pts:
            if yi < best:
                front.append((xi, yi))
                best = yi
        ax.plot(*zip(*front), "--", lw=1)
    ax.axvline(6.0, color="grey", lw=1, ls=":")
    ax.axhline(1.0, color="grey", lw=1, ls=":")
    ax.text(6.05, 0.02, "6× decode", fontsize=7, color="grey", transform=ax.get_xaxis_transform())
    ax.set_xlabel("decode + tracking + SfM wall time ÷ merely decoding the video (same run)")
    ax.set_ylabel("mean position error after Sim(3) (mm)")
    ax.set_yscale("log")
    ax.set_title("panocomp SfM sweep: width / features@1024 / keyframe parallax° / dense step "
                 "(ringed: default)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def occluded_copy(seq: Path, out: Path, a: int, b: int) -> Path:
    """``seq`` with frames [a, b) replaced by a hand over the lens (dark noise): a tracking break."""
    from panocomp.engine.video import VideoReader, VideoWriter

    if (out / "video.mp4").is_file():
        return out
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(seq / "groundtruth.tum", out / "groundtruth.tum")
    rng = np.random.default_rng(0)
    with VideoReader(seq / "video.mp4") as reader, \
            VideoWriter(out / "video.mp4", reader.width, reader.height, reader.fps, crf=16) as writer:
        for i, frame in reader.frames():
            writer.write((rng.random(frame.shape) * 40 + 20).astype(np.uint8) if a <= i < b else frame)
    return out


def cmd_break(args):
    """A circle_jitter video with a 6-frame occlusion in the middle: before/after issue 18."""
    seq = ensure_sequence(args.data, "circle_jitter", args.frames, args.width, args.seed)
    a = args.frames * 5 // 12
    occ = occluded_copy(seq, args.data / f"occluded_{seq.name}", a, a + 6)
    rows = {}
    for variant in ("", "before_issue18"):
        v = VARIANTS[variant]
        r = run_ours(occ, occ / f"ours_{variant or 'default'}", v.get("working_width"), loop=v.get("loop"),
                     keyframe_points=v.get("keyframe_points"), split_rounds=v.get("split_rounds"))
        r["occluded_frames"] = [a, a + 6]
        rows[variant or "defaults"] = r
        print(json.dumps(r, indent=1), flush=True)
    write_json(f"sfm_break_{args.width}x{args.frames}.json", {"machine": machine(), "rows": rows})


REAL_CLIP = ROOT.parent / "shared" / "assets" / "video" / "alcatraz_walk_ricoh_640x322.mp4"


def cmd_real(args):
    """The real handheld clip (no ground truth): frames registered, reprojection error in the
    video's pixels, and how smooth the path is (largest step and median change of step, each
    over the median step), at the default settings and at ``--working-width`` values given."""
    from panocomp.sfm.params import TrackOptions
    from panocomp.sfm.pipeline import track_video

    if not REAL_CLIP.is_file():
        raise SystemExit(f"{REAL_CLIP} is missing")
    path = RESULTS / "sfm_real_alcatraz.json"
    payload = json.loads(path.read_text()) if path.is_file() else {"rows": {}}
    rows = payload["rows"]
    for ww in args.real_widths:
        opts = TrackOptions(working_width=ww)
        label = f"w{ww}{args.tag}"
        if args.legacy:   # issue 18's additions off: the numbers "before"
            opts.sfm.loop.enabled = False
            opts.tracking.reacquire = False
            opts.sfm.keyframe_points = False
            opts.sfm.bundle.split_rounds = 3
            label += "_before_issue18"
        out = args.data / "real" / label
        t, cpu = time.perf_counter(), time.process_time()
        rec = track_video(REAL_CLIP, out, opts)
        wall, cpu = time.perf_counter() - t, time.process_time() - cpu
        c = rec.trajectory.centres
        step = np.linalg.norm(np.diff(c, axis=0), axis=1)
        accel = np.linalg.norm(np.diff(c, 2, axis=0), axis=1)
        e = rec.report["reprojection_error_video_px"]
        rows[label] = {"working_size": rec.report["working_size"], "frames": len(c),
                          "points": rec.report["points"], "points_structure": rec.report.get("points_structure"),
                          "loop_closure": {k: v for k, v in rec.report["loop_closure"].items()
                                           if k != "loop_closures"},
                          "loop_closures": rec.report["loop_closure"]["loop_closures"][:20],
                          "breaks": rec.report["breaks"],
                          "registered": int(rec.registered.sum()), "wall_s": wall, "cpu_s": cpu,
                          "reproj_median_px": e["median"], "reproj_p90_px": e["p90"],
                          "max_step_over_median": float(step.max() / np.median(step)),
                          "median_accel_over_median_step": float(np.median(accel) / np.median(step)),
                          "observations_used": rec.report["observations_used"],
                          "observations_tracked": rec.report["observations_tracked"],
                          "track_splitting_rounds": len(rec.report["track_splitting"]),
                          "decode_full_s": decode_floor(REAL_CLIP)}
        print(json.dumps(rows[label], indent=1), flush=True)
        write_json("sfm_real_alcatraz.json", {"machine": machine(), "video": REAL_CLIP.name, "rows": rows})


def _points_cell(r) -> str:
    if "points" not in r:
        return "–"
    return f"{r['points']} ({r.get('points_structure') or r['points']})"


def _loop_cell(r) -> str:
    lc = r.get("loop_closure")
    if not lc:
        return "–"
    if not lc.get("enabled"):
        return "off"
    return f"{len(r.get('loop_closures', []))} ({lc['tracks_merged']} tracks merged)"


def _reacquired_cell(r) -> str:
    tb = r.get("tracking_breaks") or {}
    rq = tb.get("reacquired") or []
    if not rq:
        return "none" if tb else "–"
    return "; ".join(f"{x['tracks']} of {x['of']} in frame {x['frame']} (from {x['from_frame']})" for x in rq)


def _breaks_cell(r) -> str:
    b = r.get("breaks")
    return "–" if not b else f"{len(b['joined'])} / {len(b['not_joined'])}"


def cmd_report(args):
    lines = ["# SfM benchmark", ""]
    for ours_file in sorted(RESULTS.glob("sfm_ours_*.json")):
        ours = json.loads(ours_file.read_text())
        colmap_file = RESULTS / ours_file.name.replace("ours", "colmap")
        peer = json.loads(colmap_file.read_text())["rows"] if colmap_file.is_file() else {}
        m = ours["machine"]
        lines += [f"## {ours_file.stem}", "",
                  f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}; date {m['date']}; "
                  f"command `{m['command']}`.", "",
                  "| path | ours mm (mean ± std) | ends / middle mm | points | % path | rot ° | reg. | time s | decode s "
                  "| ×decode | pycolmap mm | pycolmap reg. | pycolmap s/frame | time ratio | paper mm |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, r in ours["rows"].items():
            p = peer.get(name, {}) or peer.get(name.split("_before")[0].split("_full_res")[0], {})
            ratio = (p["per_frame_s"] / (r["wall_s"] / r["frames"])) if p.get("per_frame_s") else None
            lines.append(
                f"| {name} | {r['pos_mean_mm']:.3f} ± {r['pos_std_mm']:.3f} | "
                + (f"{r['ends_mm']:.3f} / {r['middle_mm']:.3f}" if "ends_mm" in r else "–")
                + f" | {r.get('points', '–')} | {r['pos_mean_pct']:.4f} | "
                f"{r['rot_mean_deg']:.4f} | {r['registered']}/{r['frames']} | {r['wall_s']:.1f} | "
                f"{r['decode_full_s']:.1f} | {r['ratio_to_decode']:.1f} | "
                + (f"{p['pos_mean_mm']:.3f} ± {p['pos_std_mm']:.3f} | {p['registered']}/{p['frames']} | "
                   f"{p['per_frame_s']:.2f} | {ratio:.1f}× |" if p.get("pos_mean_mm") is not None
                   else (f"failed: {p['error']} | {p['registered']}/{p['frames']} | {p['per_frame_s']:.2f} | – |"
                         if p.get("error") else "– | – | – | – |"))
                + f" {PAPER_MM.get(name, '–')} |")
        lines += ["", "Errors after Sim(3) alignment of camera centres; rotations after an orientation fit "
                  "with one constant camera-frame correction (pycolmap's camera axes differ by 180°). "
                  "pycolmap runs on every 3rd frame (100 of 300), native EQUIRECTANGULAR camera, CPU. "
                  "\"×decode\" is our decode + tracking + SfM wall time over merely decoding the same video "
                  "(every frame to an RGB array at its own size), measured in the same run; \"time ratio\" compares seconds per frame. The 2-core "
                  "machine was shared with other jobs during these runs: read times as upper bounds.", ""]
    for sweep_file in sorted(RESULTS.glob("sfm_sweep_*.json")):
        sweep = json.loads(sweep_file.read_text())
        plot_sweep(sweep["rows"], RESULTS / f"{sweep_file.stem.replace('sweep', 'pareto')}.png")
        m = sweep["machine"]
        lines += [f"## {sweep_file.stem} (plot: {sweep_file.stem.replace('sweep', 'pareto')}.png)", "",
                  f"Machine: {m['cpu']}, {m['cores']} cores; date {m['date']}; command `{m['command']}`.", "",
                  "| sequence | working width | features | keyframe parallax ° | dense step | mm | s/frame | ×decode |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in sweep["rows"]:
            lines.append(f"| {r['sequence']} | {r['working_width']} | {r['features']} | {r['parallax']} | "
                         f"{r['dense_step']} | {r['pos_mean_mm']:.3f} | {r['wall_s'] / r['frames']:.3f} | "
                         f"{r['ratio_to_decode']:.1f} |")
        lines.append("")
    import sfm_seeds

    lines += sfm_seeds.markdown(RESULTS)
    import sfm_solve

    lines += sfm_solve.markdown(RESULTS)
    for f in sorted(RESULTS.glob("sfm_break_*.json")):
        b = json.loads(f.read_text())
        m = b["machine"]
        lines += [f"## {f.stem}: a tracking break (frames {next(iter(b['rows'].values()))['occluded_frames']} "
                  "covered by a hand: dark noise)", "",
                  f"Machine: {m['cpu']}, {m['cores']} cores; date {m['date']}; command `{m['command']}`.", "",
                  "| run | working size | mm (all frames) | ends / middle mm | registered | tracks re-acquired "
                  "| breaks joined / not | points |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, r in b["rows"].items():
            lines.append(f"| {name} | {r['working_size'][0]}×{r['working_size'][1]} | {r['pos_mean_mm']:.3f} | "
                         f"{r['ends_mm']:.3f} / {r['middle_mm']:.3f} | {r['registered']}/{r['frames']} | "
                         f"{_reacquired_cell(r)} | {_breaks_cell(r)} | {r['points']} |")
        lines += ["", "The occluded frames are unregistered and interpolated (counted in the error); before issue 18 "
                  "the piece after the break was an unconnected reconstruction.", ""]
    real_file = RESULTS / "sfm_real_alcatraz.json"
    if real_file.is_file():
        real = json.loads(real_file.read_text())
        m = real["machine"]
        lines += [f"## Real handheld clip: {real['video']} (no ground truth)", "",
                  f"Machine: {m['cpu']}, {m['cores']} cores; date {m['date']}; command `{m['command']}`.", "",
                  "| run | working size | registered | median reproj. px (video) | p90 px | largest step ÷ median "
                  "| median Δstep ÷ median step | observations used / tracked | points (of the BA) | loop closures "
                  "| breaks joined / not | time s | ×decode |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, r in real["rows"].items():
            lines.append(f"| {name} | {r['working_size'][0]}×{r['working_size'][1]} | {r['registered']}/{r['frames']} | "
                         f"{r['reproj_median_px']:.3f} | {r['reproj_p90_px']:.3f} | {r['max_step_over_median']:.2f} | "
                         f"{r['median_accel_over_median_step']:.3f} | {r['observations_used']} / "
                         f"{r['observations_tracked']} | {_points_cell(r)} | {_loop_cell(r)} | {_breaks_cell(r)} | "
                         f"{r['wall_s']:.1f} | {r['wall_s'] / r['decode_full_s']:.1f} |")
        lines += ["", "Reprojection errors are over the observations used (tracks, or consistent pieces of "
                  "drifting tracks, with a point; within 1°), in pixels of the 640-px video.", ""]
    out = RESULTS / "sfm.md"
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=["run", "colmap", "reeval-colmap", "sweep", "real", "break", "report"])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--step", type=int, default=3, help="pycolmap: every n-th frame")
    ap.add_argument("--paths", nargs="+", default=PATHS)
    ap.add_argument("--reuse", action="store_true",
                    help="sweep: score runs already finished in the sequence folders instead of repeating them")
    ap.add_argument("--data", type=Path, default=ROOT / "bench" / "data")
    ap.add_argument("--real-widths", type=int, nargs="+", default=[512, 640],
                    help="real: working widths to track the real clip at")
    ap.add_argument("--variants", nargs="+", default=[""], choices=list(VARIANTS),
                    help="run: '' (defaults), before_issue18, full_res")
    ap.add_argument("--tag", default="",
                    help="real: suffix of the row's name (keeps an earlier row of the same width)")
    ap.add_argument("--legacy", action="store_true",
                    help="real: with loop closure, re-acquisition and keyframe points off (before issue 18)")
    args = ap.parse_args()
    {"run": cmd_run, "colmap": cmd_colmap, "reeval-colmap": cmd_reeval_colmap, "sweep": cmd_sweep,
     "real": cmd_real, "break": cmd_break, "report": cmd_report}[args.command](args)


if __name__ == "__main__":
    main()
