"""Stages as worker processes (``--progress-json``, app.pipeline.jobs): the protocol's lines, a job's
events and states, ETA, garbage and crashes, cancel by SIGTERM / SIGINT without a half-written
cache, and which stages are stale."""
import json
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from panocomp.app.pipeline.jobs import (CANCELLED, DONE, FAILED, QUEUED, StageEta, StageJob, process_argv,
                                        stale_stages)
from panocomp.engine.progress import JsonListener, parse_event
from panocomp.engine.project import load_project, save_project

TIMEOUT = 120.0


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class Lines:
    def __init__(self):
        self.text = ""

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def collect(job_argv, **kw):
    events, lock = [], threading.Lock()

    def on_event(ev):
        with lock:
            events.append(ev)
    return StageJob(job_argv, on_event, **kw), events


def scripted(script: str, **kw):
    """A job whose worker is a Python script standing in for panocomp (garbage, crashes, hangs)."""
    job, events = collect(["fake"], **kw)
    job.command = [sys.executable, "-c", textwrap.dedent(script)]
    return job, events


# --- the protocol ------------------------------------------------------------------------------

def test_json_listener_throttles_each_stage_but_keeps_first_and_last():
    clock, out = Clock(), Lines()
    listener = JsonListener(out, interval=0.1, clock=clock)
    progress = listener.progress()
    track, light = progress.sub("track"), progress.sub("light")
    for i in range(1, 101):
        clock.now = i * 0.01                  # 1 s in all: ~10 lines a stage, not 100
        track.update(i, 100, "tracking")
        light.update(i, 100)
    listener.log("a line")
    events = [json.loads(line) for line in out.text.splitlines()]
    per = {s: [e for e in events if e.get("stage") == s] for s in ("track", "light")}
    for stage, evs in per.items():
        assert 9 <= len(evs) <= 12 and evs[0]["done"] == 1 and evs[-1]["done"] == 100
        assert all(e["event"] == "progress" and e["total"] == 100 for e in evs)
    assert events[-1] == {"event": "log", "text": "a line"}
    listener.cancel_event.set()
    with pytest.raises(Exception, match="cancelled"):
        track.update(1, 2)


def test_garbage_lines_are_log_events():
    assert parse_event('{"event": "done", "result": {}}\n') == {"event": "done", "result": {}}
    for junk in ("[W onnxruntime] slow", "", "{not json", '["event"]', '{"no": "event"}'):
        assert parse_event(junk + "\n") == {"event": "log", "text": junk}


def test_eta_follows_the_stage_rate_and_restarts_with_it():
    clock = Clock()
    eta = StageEta(clock)
    assert eta.update("track", 0, 100) is None
    clock.now = 2.0
    assert eta.update("track", 20, 100) == pytest.approx(8.0)     # 10 per second, 80 to go
    clock.now = 4.0
    assert eta.update("track", 40, 100) == pytest.approx(6.0)
    assert eta.update("track", 100, 100) == 0.0
    assert eta.update("track", 0, 50) is None                      # a new run of the stage


# --- a job's life ------------------------------------------------------------------------------

def test_a_job_reports_progress_logs_and_its_result_tolerating_garbage():
    job, events = scripted("""
        import json, sys, time
        print("garbage before", flush=True)
        for i in range(3):
            print(json.dumps({"event": "progress", "stage": "s", "done": i + 1, "total": 3, "text": ""}), flush=True)
            time.sleep(0.6)
        print('{"event": "progress", "stage": "s", "done": "x"}', flush=True)
        print("to stderr", file=sys.stderr, flush=True)
        print(json.dumps({"event": "done", "result": {"answer": 42}}), flush=True)
    """)
    assert job.state == QUEUED
    job.start()
    assert job.wait(TIMEOUT) == DONE and job.returncode == 0 and job.result == {"answer": 42}
    kinds = [e.kind for e in events]
    assert kinds[0] == "state" and events[0].state == "running"
    assert kinds[-1] == "state" and events[-1].state == DONE and kinds.count("state") == 2
    logs = {(e.text, e.stream) for e in events if e.kind == "log"}
    assert ("garbage before", "stdout") in logs and ("to stderr", "stderr") in logs
    assert any("done" in text and "x" in text for text, _ in logs)      # a malformed event: logged
    progress = [e for e in events if e.kind == "progress"]
    assert [p.done for p in progress] == [1, 2, 3] and progress[-1].eta_s == 0.0
    assert progress[1].eta_s is not None and 0 < progress[1].eta_s < 5
    assert job.progress["s"].done == 3 and "garbage before" in job.log_lines()


def test_a_crashing_worker_fails_with_its_last_words_and_an_error_event_is_kept():
    job, events = scripted("""
        import sys
        print("Segmentation fault in libfoo", file=sys.stderr, flush=True)
        sys.exit(3)
    """)
    assert job.start().wait(TIMEOUT) == FAILED
    assert "exit code 3" in job.error and "Segmentation fault in libfoo" in job.error
    assert events[-1].kind == "state" and events[-1].message == job.error
    job, events = scripted("""
        import json, sys
        print(json.dumps({"event": "error", "message": "clip.mp4: not a video"}), flush=True)
        sys.exit(2)
    """)
    assert job.start().wait(TIMEOUT) == FAILED and job.error == "clip.mp4: not a video"
    assert [e.kind for e in events][-2:] == ["error", "state"]


def test_a_worker_that_ignores_sigterm_is_killed():
    job, events = scripted("""
        import signal, time
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print("ready", flush=True)
        time.sleep(60)
    """, kill_after_s=0.5)
    ready = threading.Event()
    job._on_event = lambda ev: ready.set() if ev.text == "ready" else None
    job.start()
    assert ready.wait(TIMEOUT)
    job.cancel()
    assert job.wait(TIMEOUT) == CANCELLED and job.returncode == -signal.SIGKILL


def test_a_queued_job_cancelled_never_starts_and_bad_arguments_fail_with_one_line(tmp_path):
    job, events = collect(["process", str(tmp_path)])
    job.cancel()
    assert job.state == CANCELLED and job.start().state == CANCELLED and job._proc is None
    assert [(e.kind, e.state) for e in events] == [("state", CANCELLED)]
    job, events = collect(["process", str(tmp_path / "nowhere")])
    assert job.start().wait(TIMEOUT) == FAILED and job.returncode == 2
    assert "nowhere" in job.error and "\n" not in job.error
    assert [e.kind for e in events if e.kind != "log"] == ["state", "error", "state"]


# --- the real stages ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def synth_project(tmp_path_factory):
    """A small synthetic render made into a project (real tracking and lighting run on it)."""
    tmp = tmp_path_factory.mktemp("jobs")
    for args in (["synth", tmp / "s", "--frames", "30", "--width", "320", "--samples", "1", "--quiet"],
                 ["new", tmp / "p", tmp / "s" / "video.mp4"]):
        r = subprocess.run([sys.executable, "-m", "panocomp.app", *map(str, args)], capture_output=True,
                           text=True, timeout=TIMEOUT)
        assert r.returncode == 0, r.stderr
    return tmp / "p"


def cache_leftovers(root: Path) -> list[str]:
    return [str(p) for p in (root / "cache").rglob(".tmp-*")] + [str(p) for p in (root / "cache").rglob(".old-*")]


def test_process_job_cancelled_mid_stage_leaves_a_clean_cache_and_reruns(synth_project):
    project = load_project(synth_project)
    assert stale_stages(project) == ["proxy", "track", "light"]
    assert process_argv(project) == ["process", str(project.root), "--progress-json"]

    def on_event(ev):
        events.append(ev)
        if ev.kind == "progress" and ev.stage == "probes":
            job.cancel()                      # the light stage is writing its entry now
    events = []
    job = StageJob(process_argv(project), on_event)
    job.start()
    assert job.wait(TIMEOUT) == CANCELLED and job.returncode == 130
    assert [e.kind for e in events][-2:] == ["cancelled", "state"]
    steps = [e.text for e in events if e.kind == "progress" and e.stage == "process"]
    assert steps[:3] == ["proxy", "track", "light"]
    assert not (project.cache_dir / "light").exists() or not any((project.cache_dir / "light").iterdir())
    assert cache_leftovers(project.root) == []
    assert stale_stages(project) == ["light"]             # the proxy and the SfM were complete

    events = []
    job = StageJob(process_argv(project), lambda ev: events.append(ev))
    assert job.start().wait(TIMEOUT) == DONE, job.error
    assert job.result == {"command": "process", "exit_code": 0}
    assert any(e.kind == "log" and e.text.startswith("track: up to date") for e in events)
    assert stale_stages(project) == [] and cache_leftovers(project.root) == []
    assert any(e.kind == "progress" and e.eta_s is not None and e.eta_s > 0 for e in events)

    project.settings.probe_segments = 6 if project.settings.probe_segments != 6 else 5
    save_project(project)
    assert stale_stages(load_project(synth_project)) == ["light"]


def test_sigint_cancels_a_worker_too(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "panocomp.app", "synth", str(tmp_path / "s"), "--frames", "200",
                          "--width", "256", "--progress-json"], stdout=subprocess.PIPE, text=True)
    lines = []
    for line in p.stdout:
        lines.append(json.loads(line))          # every stdout line is a protocol event
        if len(lines) == 2:
            p.send_signal(signal.SIGINT)
    assert p.wait(TIMEOUT) == 130 and lines[-1] == {"event": "cancelled"}
    assert any(e["event"] == "progress" for e in lines)
