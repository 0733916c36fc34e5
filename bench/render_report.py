"""bench/results/render.md from the compositing benchmark's JSON files (bench/render.py report)."""
from __future__ import annotations

import json
import statistics
from pathlib import Path


def _machine_line(m: dict, gl: dict | None) -> str:
    renderer = f"; OpenGL: {gl['GL_RENDERER']}" if gl else ""
    return (f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}{renderer}; date {m['date']}; "
            f"command `{m['command']}`.")


def _lock_lines(path: Path) -> list[str]:
    doc = json.loads(path.read_text())
    t = doc["target_px"]
    lines = [f"## Object lock ({path.stem})", "", _machine_line(doc["machine"], doc.get("gl")), "",
             f"Target: ≤ {t['median']} px median, ≤ {t['max']} px max at 1920×960. Errors in pixels of the "
             "equirect frame (the angle between the drawn and the true bearing × W/2π; the wrapped (u, v) "
             "distance, which grows near the poles, in the last column). *render*: drawn centre against the "
             "projection through the estimated (levelled) pose — the renderer's own error; *pose*: estimated "
             "against ground-truth projection — what tracking and the Sim(3) leave.", "",
             "| clip | marker | latitude range ° | frames at the seam | total median | total max | (u,v) max "
             "| render median | render max | pose median | pose max |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in doc["rows"].items():
        for label, m in r["markers"].items():
            lat = m.get("latitude_range_deg")
            lines.append(f"| {name} | {label} ({m['radius_m'] * 100:.1f} cm) | "
                         + (f"{lat[0]:.0f} … {lat[1]:.0f} | {m['frames_near_seam']} | " if lat else "– | – | ")
                         + f"{m['total_median_px']:.3f} | {m['total_max_px']:.3f} | {m['total_uv_max_px']:.3f} | "
                         f"{m['render_median_px']:.3f} | {m['render_max_px']:.3f} | {m['pose_median_px']:.3f} | "
                         f"{m['pose_max_px']:.3f} |")
    lines += ["", "| clip | frames | Sim(3) centre RMS mm | rotation RMS ° | centres-only Umeyama off by ° "
              "| all markers median px | max px | exported H.264: median px | max px | export fps | meets target |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in doc["rows"].items():
        ex = r.get("export", {})
        ok = r["median_px"] <= t["median"] and r["max_px"] <= t["max"]
        lines.append(f"| {name} | {r['frames']} | {r['sim3']['centre_rms_mm']:.2f} | "
                     f"{r['sim3']['rotation_rms_deg']:.4f} | {r['sim3']['centres_only_umeyama_off_by_deg']:.2f} | "
                     f"{r['median_px']:.3f} | "
                     f"{r['max_px']:.3f} | " + (f"{ex['median_px']:.3f} | {ex['max_px']:.3f} | {ex['fps']:.2f} | "
                                                if ex else "– | – | – | ") + ("yes" if ok else "**no**") + " |")
    return lines + [""]


SPEED_ROWS = [
    ("decode", "decode only (VideoReader, every frame)"),
    ("decode_encode_floor", "decode + H.264 encode, the floor (VideoReader → VideoWriter)"),
    ("export_equirect", "export, equirect (helmet + mirror sphere, with the key lights of the header)"),
    ("export_equirect_no_objects", "export, equirect, no objects (copied through)"),
    ("composite_equirect", "composite only, equirect (frames in memory)"),
    ("composite_equirect_moving", "… the helmet sliding (its shadow map redrawn every frame)"),
    ("composite_equirect_all_faces", "… skips off (every cube face drawn whole, every pixel composited)"),
    ("composite_equirect_no_plane", "… no ground plane (no plane change, no shadows)"),
    ("composite_equirect_no_objects", "… without objects"),
    ("perspective_1280x720", "viewport: perspective 1280×720 looking at the objects (4× MSAA)"),
    ("perspective_1280x720_no_msaa", "… without MSAA (`View(samples=0)`)"),
    ("perspective_1280x720_interactive", "… as the editor draws it while the view moves or plays (640×360, no MSAA)"),
    ("perspective_1280x720_objects_behind", "… looking away (objects culled)"),
    ("perspective_1280x720_objects_behind_unculled", "… looking away, skips off (drawn and composited whole)"),
]


def _speed_lines(path: Path) -> list[str]:
    doc = json.loads(path.read_text())
    rows = doc["rows"]
    floor = rows["decode_encode_floor"]["fps"]
    lines = [f"## Speed ({path.stem})", "", _machine_line(doc["machine"], doc.get("gl")), "",
             f"{doc['video']} ({doc['size'][0]}×{doc['size'][1]}, {doc['frames']} frames; in-memory rows over "
             f"its first {doc['memory_frames']}), objects: {', '.join(doc['objects'])}; key lights: "
             f"{', '.join(doc['key_lights']) or 'none'}; shadow pass present: {'yes' if doc['shadow_pass'] else 'no'}; "
             f"medians of {doc['repeats']} repeats; CRF {doc['crf']}; compositor setup (models, probes) "
             f"{doc['compositor_setup_s']:.2f} s, not in the rows.", "",
             "| what | fps | time ÷ decode+encode floor | CPU time ÷ the floor's (all threads) |", "|---|---|---|---|"]
    floor_cpu = rows["decode_encode_floor"].get("cpu_seconds")

    def cpu_ratio(row) -> str:
        if not floor_cpu or "cpu_seconds" not in row:
            return "–"
        return f"{statistics.median(row['cpu_seconds']) / statistics.median(floor_cpu) * doc['frames'] / row_frames(row):.2f}"

    def row_frames(row) -> float:
        return float(row["fps"] * statistics.median(row["seconds"]))

    for key, text in SPEED_ROWS:
        if key in rows:
            lines.append(f"| {text} | {rows[key]['fps']:.2f} | {floor / rows[key]['fps']:.2f} | {cpu_ratio(rows[key])} |")
    return lines + ["", "Targets: equirect export ≤ 2× the floor; perspective 1280×720 ≥ 30 fps on llvmpipe "
                    "(≥ 200 fps on a GPU: no GPU was lent to this run).", ""]


def _real_lines(path: Path) -> list[str]:
    doc = json.loads(path.read_text())
    lines = [f"## Real footage ({doc['video']})", "", _machine_line(doc["machine"], doc.get("gl")), "",
             f"{doc['size'][0]}×{doc['size'][1]}, {doc['frames']} frames; process "
             + (f"{doc['process_s']:.0f} s" if doc.get("process_s") else "reused")
             + f"; export {doc['export_fps']:.2f} fps (audio kept: {doc['audio_kept']}); key lights: "
             f"{', '.join(lt['kind'] or '?' for lt in doc['key_lights']) or 'none'}; shadow pass present: "
             f"{'yes' if doc['shadow_pass'] else 'no'}. Contact sheet `{doc['sheet']}` (frames "
             f"{', '.join(map(str, doc['sheet_frames']))}): left the exported equirect frame, right a "
             "50° perspective view towards the helmet (distances in camera heights: "
             f"{doc.get('sheet_helmet_distance_camera_heights')}).", ""]
    return lines


def write_report(results: Path) -> Path:
    """``results``/render.md from the JSONs there and the hand-written render_notes.md."""
    lines = ["# Compositing benchmark", ""]
    for p in sorted(results.glob("render_lock_*.json")):
        lines += _lock_lines(p)
    for p in sorted(results.glob("render_speed_*.json")):
        lines += _speed_lines(p)
    real = results / "render_real_alcatraz.json"
    if real.is_file():
        lines += _real_lines(real)
    notes = results / "render_notes.md"          # what a person saw and concluded, written by hand
    if notes.is_file():
        lines += [notes.read_text().strip(), ""]
    out = results / "render.md"
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())
    return out
