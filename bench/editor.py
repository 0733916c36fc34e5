"""Editor benchmark: launch to first frame, scrub latency, playback rate and the UI's longest stall
while processing runs. Each measurement runs the real editor (MainWindow, viewport, panels) in a
child process of its own, on a display:

    xvfb-run -a -s "-screen 0 1920x1200x24" .venv/bin/python bench/editor.py prepare
    xvfb-run -a -s "-screen 0 1920x1200x24" .venv/bin/python bench/editor.py all [--repeats 5]

``prepare`` (once; minutes) builds under bench/data/editor/ (git-ignored): the processed demo
(`panocomp demo --no-editor`), a 1920×960 60-frame `panocomp synth` clip made a project, processed,
with a sphere standing on its floor (it casts a shadow), and a small unprocessed 320×160 project
(copied fresh for every stall run).

- launch: from just before the parent spawns ``python -c <what python -m panocomp.app.editor DEMO
  does>`` to the viewport's ``frame_presented`` (CLOCK_MONOTONIC is system-wide, so both processes
  read the same clock): interpreter start, imports, QApplication, the window, the project, the
  first composited paint — all of it. Stamps of each step say what dominates.
- scrub: the mouse moved on the timeline's scrub bar (button held) to a new frame, to that frame's
  ``frame_presented``; steps (the next frames, a slow drag) and jumps (random frames) on the
  1920×960 clip with its sphere, at the default window size of a new user.
- playback: the window sized so the viewport is 1280×720, Play from frame 0 to the end: frames
  presented per second and the frames the playback clock skipped (``Playback.frames_dropped``).
- stall: a 10 ms QTimer's gaps while the tasks panel's Process job runs on the small project (wall
  time, and the UI thread's own CPU time in each gap, which tells our work from the OS's delay).

Besides ``frame_presented`` (the end of the viewport's paint), launch, scrub and playback also
record the viewport's next ``frameSwapped`` (its GL work finished and the window composed: on
screen), and launch the first swap with the shot's objects drawn (the results are read off the UI
thread, so the first frame may show the video before the objects). ``BENCH_PLAYBACK_SCALE``
(playback child): the viewport's INTERACTIVE_SCALE for that run, an experiment.

Every row records os.getloadavg() before and after: the machine is shared.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "data" / "editor"
RESULTS = ROOT / "bench" / "results"
PY = sys.executable
TARGETS = {"launch_s": 2.0, "scrub_ms": 100.0, "playback_fps": 24.0, "stall_ms": 50.0}
VIEWPORT = (1280, 720)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402


def cli(*args, cwd=None) -> None:
    r = subprocess.run([PY, "-m", "panocomp.app", *map(str, args)], cwd=cwd, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"panocomp {' '.join(map(str, args))} failed:\n{r.stderr}")


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# --- data ------------------------------------------------------------------------------------------

def prepare() -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    from panocomp.app.pipeline import light_result
    from panocomp.engine.project import load_project

    demo = DATA / "demo"
    if not (demo / "project.json").is_file() or light_result(load_project(demo)) is None:
        print("building the processed demo …", flush=True)
        cli("demo", "--no-editor", "--quiet", demo)
    hd = DATA / "hd"
    if not (hd / "project.json").is_file():
        print("rendering the 1920×960 clip …", flush=True)
        cli("synth", DATA / "hd_synth", "--frames", "60", "--width", "1920", "--samples", "1", "--env-width", "32",
            "--quiet")
        cli("new", hd, DATA / "hd_synth" / "video.mp4")
    if light_result(load_project(hd)) is None:
        print("processing it …", flush=True)
        cli("process", hd, "--quiet")
    project = load_project(hd)
    if not project.objects:
        stand_a_sphere(project)
    small = DATA / "small"
    if not (small / "project.json").is_file():
        cli("synth", DATA / "small_synth", "--frames", "30", "--width", "320", "--samples", "1", "--env-width", "32",
            "--quiet")
        cli("new", small, DATA / "small_synth" / "video.mp4")
    print("data ready in", DATA)


def stand_a_sphere(project) -> None:
    """A white sphere on the floor in front of the camera of frame 0, a quarter camera height wide."""
    from gltf_sphere import write_sphere_glb
    from panocomp.app.pipeline.document import SceneDocument
    from panocomp.app.pipeline.scene_edit import add_object, scene_world

    world = scene_world(project)
    height = (world.trajectory.centres[0][1] - world.floor_y) * (world.metres_per_unit or 1.0)
    model = write_sphere_glb(project.root / "models" / "sphere.glb", base=(0.9, 0.9, 0.9), roughness=0.6)
    doc = SceneDocument(project)
    add_object(doc, model, on_ground=True, frame=0, scale=0.25 * height)
    doc.save()


# --- the children (run with ``_child KIND ...``) ------------------------------------------------------

def _fresh_settings() -> None:
    from PySide6.QtCore import QSettings

    QSettings.setPath(QSettings.IniFormat, QSettings.UserScope, tempfile.mkdtemp(prefix="panocomp-bench-"))


def _emit(result: dict) -> None:
    print("RESULT " + json.dumps(result), flush=True)


def child_launch(project: str) -> None:
    """What ``python -m panocomp.app.editor PROJECT`` does, with stamps; exits at the first frame."""
    stamps = {"interpreter": time.monotonic()}
    from panocomp.app.editor import app as editor_app, main_window

    stamps["imports"] = time.monotonic()
    _fresh_settings()
    make_app = editor_app.application

    def application():
        a = make_app()
        stamps.setdefault("qapplication", time.monotonic())
        return a

    editor_app.application = application
    base = main_window.MainWindow

    class Timed(base):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            stamps["window_built"] = time.monotonic()
            self.viewport.frame_presented.connect(self._first)
            self.actions.project_opened.connect(lambda _d: stamps.setdefault("project_opened", time.monotonic()))

        def _first(self, frame):
            if "first_frame" in stamps:
                return
            stamps["first_frame"] = time.monotonic()
            vp = self.viewport
            self._first_info = {"cpu_s": time.process_time(), "ui_thread_cpu_s": time.thread_time(),
                                "frame": frame, "viewport": list(vp.device_size()),
                                "objects_drawn": len(vp.scene.drawn_ids()), "proxy": bool(vp._video[2])}
            vp.frameSwapped.connect(self._swapped)

        def _swapped(self):
            now, vp = time.monotonic(), self.viewport
            stamps.setdefault("first_swap", now)          # the frame's GL work done and on screen
            if vp.document.objects and not vp.scene.drawn_ids():
                return                                    # the shot's objects are not drawn yet
            stamps["shot_swap"] = now                     # the frame with the shot's objects on screen
            _emit({"stamps": stamps, **self._first_info, "objects_drawn": len(vp.scene.drawn_ids())})
            os._exit(0)

    main_window.MainWindow = Timed
    from PySide6.QtCore import QTimer

    QTimer.singleShot(60000, lambda: os._exit(3))
    sys.exit(editor_app.run_editor(project))


def _open_window(project: str, size=None):
    from PySide6.QtWidgets import QApplication

    from panocomp.app.editor.app import application
    from panocomp.app.editor.main_window import MainWindow

    _fresh_settings()
    from panocomp.app.editor import main_window, project_actions

    def refuse(*args, **_kw):                # a question would block the measurement: fail instead
        raise SystemExit(f"the editor asked: {args[1:]}")

    for name in ("ask_open_file", "ask_folder", "ask_yes_no", "ask_save_changes"):
        setattr(project_actions, name, refuse)
    main_window.ask_yes_no = refuse
    app = application()
    w = MainWindow()
    if size is not None:
        w.resize(*size)
    w.show()
    assert w.actions.open_path(project)
    wait(lambda: w.viewport._video[1] is not None and not w.viewport._video[2]
         and not w.viewport._settle.isActive(), 30)
    wait_ms(300)
    QApplication.processEvents()
    return app, w


def wait(cond, seconds: float) -> None:
    """Run the event loop (as the editor's own would) until ``cond()`` holds, checked every 5 ms."""
    from PySide6.QtCore import QEventLoop, QTimer

    if cond():
        return
    end = time.monotonic() + seconds
    loop = QEventLoop()
    check = QTimer()
    check.setInterval(5)
    check.timeout.connect(lambda: (cond() or time.monotonic() > end) and loop.quit())
    check.start()
    loop.exec()
    check.stop()
    if not cond():
        raise SystemExit("timed out")


def wait_ms(ms: int) -> None:
    from PySide6.QtCore import QEventLoop, QTimer

    loop = QEventLoop()
    QTimer.singleShot(ms, loop.quit)
    loop.exec()


def child_scrub(project: str, moves: int) -> None:
    import random

    from PySide6.QtCore import QEvent, QEventLoop, QPointF, Qt, QTimer
    from PySide6.QtGui import QMouseEvent
    from PySide6.QtWidgets import QApplication

    app, w = _open_window(project)
    vp, bar = w.viewport, w.panels["timeline"].bar
    presented: dict[int, float] = {}
    swapped: dict[int, float] = {}           # the first buffer swap after a frame's paint: on screen
    vp.frame_presented.connect(lambda f: presented.setdefault(f, time.perf_counter()))
    vp.frameSwapped.connect(lambda: vp._presented is not None and swapped.setdefault(vp._presented,
                                                                                      time.perf_counter()))
    y = bar.height() / 2

    def send(kind, frame, button, buttons):
        pos = QPointF(bar.x_of(frame), y)
        QApplication.sendEvent(bar, QMouseEvent(kind, pos, bar.mapToGlobal(pos), button, buttons, Qt.NoModifier))

    def move_to(frame) -> tuple[float | None, float | None]:
        """(ms to the frame's paint, ms to the swap that put it on screen)."""
        presented.pop(frame, None)
        swapped.pop(frame, None)
        loop = QEventLoop()
        done = vp.frameSwapped.connect(lambda: frame in swapped and loop.quit())
        QTimer.singleShot(5000, loop.quit)
        t = time.perf_counter()
        send(QEvent.MouseMove, frame, Qt.NoButton, Qt.LeftButton)
        if frame not in swapped:
            loop.exec()
        vp.frameSwapped.disconnect(done)
        return tuple(None if frame not in d else (d[frame] - t) * 1000.0 for d in (presented, swapped))

    n = w.context.document.frame_count
    send(QEvent.MouseButtonPress, 0, Qt.LeftButton, Qt.LeftButton)
    wait_ms(300)
    steps, steps_swap = zip(*[move_to(f) for f in range(1, min(n, moves + 1))])
    rng = random.Random(0)
    jumps, jumps_swap, last = [], [], min(n, moves + 1) - 1
    for _ in range(moves):
        f = rng.randrange(n)
        while abs(f - last) < 5:
            f = rng.randrange(n)
        a, b = move_to(f)
        jumps.append(a)
        jumps_swap.append(b)
        last = f
        wait_ms(30)
    send(QEvent.MouseButtonRelease, last, Qt.LeftButton, Qt.NoButton)
    _emit({"steps_ms": list(steps), "jumps_ms": jumps, "steps_swap_ms": list(steps_swap), "jumps_swap_ms": jumps_swap,
           "viewport": list(vp.device_size()),
           "video": [w.context.document.project.video_info["width"], w.context.document.project.video_info["height"]],
           "objects_drawn": len(vp.scene.drawn_ids()), "has_proxy": bool(w.context.playback.has_proxy)})
    os._exit(0)


def child_playback(project: str, plays: int) -> None:
    from PySide6.QtWidgets import QApplication

    if os.environ.get("BENCH_PLAYBACK_SCALE"):      # the experiment: a lower resolution while playing
        from panocomp.app.editor import viewport

        viewport.INTERACTIVE_SCALE = float(os.environ["BENCH_PLAYBACK_SCALE"])
    app, w = _open_window(project, (1700, 1100))
    vp = w.viewport
    for _ in range(3):                       # the window so that the viewport is VIEWPORT
        dw, dh = VIEWPORT[0] - vp.width(), VIEWPORT[1] - vp.height()
        if (dw, dh) == (0, 0):
            break
        w.resize(w.width() + dw, w.height() + dh)
        wait_ms(200)
    pb = w.context.playback
    rows = []
    for _ in range(plays):
        pb.seek(0)
        wait(lambda: vp._video[0] == 0 and not vp._video[2], 20)
        wait_ms(500)
        shown, swaps = [], []
        vp.frame_presented.connect(shown.append)
        vp.frameSwapped.connect(lambda: swaps.append(vp._presented))
        pb.frames_dropped = pb.frames_shown = 0
        t = time.perf_counter()
        pb.play()
        wait(lambda: not pb.is_playing(), 120)
        dt = time.perf_counter() - t
        vp.frame_presented.disconnect()
        vp.frameSwapped.disconnect()
        swapped = len(set(swaps) & set(shown))     # new frames that reached the screen
        rows.append({"seconds": dt, "presented": len(shown), "fps": len(shown) / dt, "swapped_fps": swapped / dt,
                     "dropped": pb.frames_dropped,
                     "shown": pb.frames_shown, "frames": pb.frame_count, "clip_fps": pb.fps})
        QApplication.processEvents()
    _emit({"plays": rows, "viewport": list(vp.device_size()), "objects_drawn": len(vp.scene.drawn_ids()),
           "shadows": [o.cast_shadows for o in w.context.document.objects]})
    os._exit(0)


def child_stall(project: str, profile: str | None) -> None:
    from PySide6.QtCore import QTimer

    from panocomp.app.editor import tasks_panel, viewport

    spans: dict[str, list] = {"job event": [], "viewport paint": []}   # (end, wall seconds) on the UI thread

    def timed(cls, name, label):
        original = getattr(cls, name)

        def wrapper(self, *a, **k):
            t = time.monotonic()
            try:
                return original(self, *a, **k)
            finally:
                spans[label].append((time.monotonic(), time.monotonic() - t))
        setattr(cls, name, wrapper)

    if os.environ.get("BENCH_QUEUED_PROGRESS"):        # the experiment: the bar repainted later, not at once
        progress = tasks_panel.JobRow._progress

        def queued(self, ev):
            self.bar.setUpdatesEnabled(False)
            try:
                progress(self, ev)
            finally:
                self.bar.setUpdatesEnabled(True)
        tasks_panel.JobRow._progress = queued
    timed(tasks_panel.JobRow, "handle", "job event")
    timed(viewport.Viewport, "paintGL", "viewport paint")
    app, w = _open_window(project)
    tasks = w.tasks
    wait(lambda: tasks.stale is not None, 30)
    ticks, last = [], [time.monotonic(), time.thread_time()]

    def tick():
        now, cpu = time.monotonic(), time.thread_time()
        ticks.append((now, now - last[0], cpu - last[1]))
        last[:] = now, cpu

    timer = QTimer()
    timer.setInterval(10)
    timer.timeout.connect(tick)
    finished = []
    tasks.job_finished.connect(lambda row, ev: finished.append((time.monotonic(), ev.state)))
    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    timer.start()
    started = time.monotonic()
    tasks.process_button.click()
    wait(lambda: bool(finished), 600)
    wait_ms(1500)                           # the results arriving: the panels rebuild from them
    timer.stop()
    if prof is not None:
        prof.disable()
        prof.dump_stats(profile)
    end = finished[0][0]
    running = [(g, c) for t, g, c in ticks if started < t <= end]
    gaps = sorted(g for g, _ in running)
    work = sorted(c for _, c in running)
    worst = max(running, key=lambda r: r[0])
    worst_t = next(t for t, g, c in ticks if g == worst[0])
    inside = {k: sum(d for e, d in v if worst_t - worst[0] < e <= worst_t) * 1000 for k, v in spans.items()}
    span_stats = {k: {"n": len([d for e, d in v if started < e <= end]),
                      "median_ms": 1000 * statistics.median([d for e, d in v if started < e <= end] or [0]),
                      "max_ms": 1000 * max([d for e, d in v if started < e <= end] or [0])} for k, v in spans.items()}
    after = [(g, c) for t, g, c in ticks if t > end]
    finish = max(after, key=lambda r: r[0]) if after else (0.0, 0.0)
    _emit({"state": finished[0][1], "seconds": end - started, "ticks": len(running),
           "longest_gap_ms": gaps[-1] * 1000, "p99_gap_ms": gaps[int(0.99 * (len(gaps) - 1))] * 1000,
           "median_gap_ms": statistics.median(gaps) * 1000, "gaps_over_50ms": sum(g > 0.05 for g in gaps),
           "most_ui_work_ms": work[-1] * 1000, "ui_work_in_longest_gap_ms": worst[1] * 1000,
           "gaps_with_ui_work_over_50ms": sum(c > 0.05 for c in work),
           "in_longest_gap_ms": inside, "ui_spans": span_stats,
           "finish_gap_ms": finish[0] * 1000, "ui_work_in_finish_gap_ms": finish[1] * 1000})
    os._exit(0)


CHILDREN = {"launch": child_launch, "scrub": child_scrub, "playback": child_playback, "stall": child_stall}


# --- the parent -------------------------------------------------------------------------------------

def run_child(kind: str, *args) -> dict:
    before = load()
    t0 = time.monotonic()
    r = subprocess.run([PY, str(Path(__file__).resolve()), "_child", kind, *map(str, args)], capture_output=True,
                       text=True, timeout=900, cwd=ROOT)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    if r.returncode or not lines:
        raise SystemExit(f"{kind} child failed (rc {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}")
    out = json.loads(lines[-1][7:])
    out["spawned"] = t0
    out["load_before"], out["load_after"] = before, load()
    return out


def med(values) -> float | None:
    values = [v for v in values if v is not None]
    return round(statistics.median(values), 2) if values else None


def bench_launch(repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        r = run_child("launch", DATA / "demo")
        t0 = r.pop("spawned")
        st = r.pop("stamps")
        r["seconds"] = st["first_frame"] - t0
        r["to_first_swap_s"] = st["first_swap"] - t0
        r["to_shot_swap_s"] = st["shot_swap"] - t0      # the first frame on screen with the objects drawn
        order = ["interpreter", "imports", "qapplication", "window_built", "project_opened", "first_frame",
                 "first_swap", "shot_swap"]
        prev, split = t0, {}
        for name in order:                # each step's share: spawn → interpreter up → … → first frame
            if name in st:
                split[name] = round(st[name] - prev, 3)
                prev = st[name]
        r["steps_s"] = split
        runs.append(r)
        print(f"launch {r['seconds']:.2f} s (swapped {r['to_first_swap_s']:.2f} s, with the objects "
              f"{r['to_shot_swap_s']:.2f} s) {split} load {r['load_before']}", flush=True)
    steps = {k: med([r["steps_s"].get(k) for r in runs]) for k in runs[0]["steps_s"]}
    return {"median_s": med(r["seconds"] for r in runs), "max_s": round(max(r["seconds"] for r in runs), 2),
            "median_to_first_swap_s": med(r["to_first_swap_s"] for r in runs),
            "median_to_shot_swap_s": med(r["to_shot_swap_s"] for r in runs),
            "median_steps_s": steps, "runs": runs}


def bench_scrub(repeats: int, moves: int) -> dict:
    runs = []
    for _ in range(repeats):
        r = run_child("scrub", DATA / "hd", moves)
        r.pop("spawned")
        runs.append(r)
        print(f"scrub steps median {med(r['steps_ms'])} ms (swapped {med(r['steps_swap_ms'])} ms), jumps median "
              f"{med(r['jumps_ms'])} ms (swapped {med(r['jumps_swap_ms'])} ms), "
              f"max {max(x for x in r['jumps_ms'] + r['steps_ms'] if x is not None):.0f} ms, load {r['load_before']}",
              flush=True)
    steps = [x for r in runs for x in r["steps_ms"] if x is not None]
    jumps = [x for r in runs for x in r["jumps_ms"] if x is not None]
    q = lambda v, p: round(sorted(v)[int(p * (len(v) - 1))], 1)  # noqa: E731
    steps_swap = [x for r in runs for x in r["steps_swap_ms"] if x is not None]
    jumps_swap = [x for r in runs for x in r["jumps_swap_ms"] if x is not None]
    return {"steps_median_ms": med(steps), "steps_p90_ms": q(steps, 0.9), "jumps_median_ms": med(jumps),
            "steps_swap_median_ms": med(steps_swap), "steps_swap_p90_ms": q(steps_swap, 0.9),
            "jumps_swap_median_ms": med(jumps_swap), "jumps_swap_p90_ms": q(jumps_swap, 0.9),
            "jumps_p90_ms": q(jumps, 0.9), "max_ms": round(max(steps + jumps), 1),
            "missed": sum(x is None for r in runs for x in r["steps_ms"] + r["jumps_ms"]), "runs": runs}


def bench_playback(repeats: int) -> dict:
    out = {}
    for name in ("hd", "demo"):
        runs = []
        for _ in range(repeats):
            r = run_child("playback", DATA / name, 2)
            r.pop("spawned")
            runs.append(r)
            print(f"playback {name}: {[round(p['fps'], 1) for p in r['plays']]} fps (swapped "
                  f"{[round(p['swapped_fps'], 1) for p in r['plays']]}), dropped "
                  f"{[p['dropped'] for p in r['plays']]}, viewport {r['viewport']}, load {r['load_before']}",
                  flush=True)
        plays = [p for r in runs for p in r["plays"]]
        out[name] = {"median_fps": med(p["fps"] for p in plays), "median_dropped": med(p["dropped"] for p in plays),
                     "median_swapped_fps": med(p["swapped_fps"] for p in plays),
                     "frames_per_play": plays[0]["frames"], "clip_fps": plays[0]["clip_fps"], "runs": runs}
    return out


def bench_stall(repeats: int, profile: bool) -> dict:
    runs = []
    for k in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            copy = Path(tmp) / "small"                   # its video stays where project.json says
            shutil.copytree(DATA / "small", copy)
            shutil.copytree(DATA / "small_synth", Path(tmp) / "small_synth")
            stats = str(DATA / "stall_ui.prof") if profile and k == 0 else ""
            r = run_child("stall", copy, stats)
        r.pop("spawned")
        runs.append(r)
        print(f"stall: longest gap {r['longest_gap_ms']:.0f} ms (UI work in it {r['ui_work_in_longest_gap_ms']:.0f} ms), "
              f"at the finish {r['finish_gap_ms']:.0f} ms (UI work {r['ui_work_in_finish_gap_ms']:.0f} ms), "
              f"most UI work {r['most_ui_work_ms']:.0f} ms, {r['gaps_over_50ms']} gaps > 50 ms of {r['ticks']}, "
              f"load {r['load_before']}", flush=True)
    return {"median_longest_gap_ms": med(r["longest_gap_ms"] for r in runs),
            "median_p99_gap_ms": med(r["p99_gap_ms"] for r in runs),
            "median_most_ui_work_ms": med(r["most_ui_work_ms"] for r in runs),
            "median_finish_gap_ms": med(r["finish_gap_ms"] for r in runs),
            "median_ui_work_in_finish_gap_ms": med(r["ui_work_in_finish_gap_ms"] for r in runs), "runs": runs}


def save(results: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / "editor.json"
    old = json.loads(path.read_text()) if path.is_file() else {}
    old.setdefault("sessions", []).append(results)
    old["latest"] = results
    path.write_text(json.dumps(old, indent=1))
    print("wrote", path)


def main(argv=None) -> None:
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "_child":
        kind, args = sys.argv[2], sys.argv[3:]
        if kind in ("scrub", "playback"):
            args[1] = int(args[1])
        if kind == "stall":
            args[1] = args[1] if len(args) > 1 and args[1] else None
        CHILDREN[kind](*args)
        return
    ap = argparse.ArgumentParser(description="editor benchmark (see the module docstring)")
    ap.add_argument("what", choices=["prepare", "launch", "scrub", "playback", "stall", "all"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--moves", type=int, default=20, help="scrub moves per run (steps and jumps each)")
    ap.add_argument("--profile", action="store_true", help="cProfile the UI thread of the first stall run")
    args = ap.parse_args(argv)
    if args.what == "prepare":
        prepare()
        return
    results = {"machine": machine(), "utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "display": os.environ.get("DISPLAY"), "load_start": load(), "targets": TARGETS}
    r = max(1, args.repeats)
    if args.what in ("launch", "all"):
        results["launch"] = bench_launch(r)
    if args.what in ("scrub", "all"):
        results["scrub"] = bench_scrub(max(1, r // 2), args.moves)
    if args.what in ("playback", "all"):
        results["playback"] = bench_playback(max(1, r // 2))
    if args.what in ("stall", "all"):
        results["stall"] = bench_stall(max(1, r // 2), args.profile)
    results["load_end"] = load()
    save(results)


if __name__ == "__main__":
    main()
