"""Background stages as worker processes, for the editor (Qt-free; the editor wraps the callback in
a queued Qt signal).

A :class:`StageJob` runs ``python -m panocomp.app ARGV --progress-json`` (app.cli.worker's protocol:
one JSON object per line) so a crash in a stage cannot take the editor down. Two threads read the
worker's stdout and stderr; every line becomes a :class:`JobEvent` handed to ``on_event`` on one of
those threads (never two at once, in the order read; a line that is not a protocol event is a
``log`` event). Progress events carry an ETA from the stage's rate so far. The last event is always
exactly one ``state`` event with the final state (done / failed / cancelled). Nothing here blocks
the caller except :meth:`StageJob.wait`.

:func:`stale_stages` says which stages ``panocomp process`` would (re)run for the project's
current settings, from the same cache keys the stages use; :func:`process_argv` is its command.
"""
from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

from panocomp.engine.progress import parse_event

from .proxy import PROXY_STAGE, proxy_key
from .stage_inputs import LIGHT_STAGE, TRACK_STAGE, light_key, project_cache, track_key

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
FINAL_STATES = (DONE, FAILED, CANCELLED)
PROGRESS_FLAG = "--progress-json"
CANCELLED_EXIT = 130         # app.cli.worker's exit code after a cancel
KILL_AFTER_S = 10.0          # a worker still running this long after SIGTERM is killed
LOG_LINES = 2000             # log lines a job keeps
ETA_MIN_S = 0.5              # no ETA before a stage has run this long


@dataclass(frozen=True)
class JobEvent:
    """One thing a job reports. ``kind``: ``state`` (the job's state changed: ``state``, and
    ``message`` for a failure), ``progress`` (``stage``, ``done`` of ``total``, ``text``, ``eta_s``),
    ``log`` (``text``; ``stream`` is "stdout" or "stderr"), ``done`` (``result``), ``error``
    (``message``: the worker's one-line error) or ``cancelled``. ``state`` is the job's state
    when the event was made."""
    kind: str
    state: str
    stage: str = ""
    done: float = 0.0
    total: float = 0.0
    text: str = ""
    eta_s: float | None = None
    result: dict | None = None
    message: str = ""
    stream: str = "stdout"


class StageEta:
    """Seconds left in one stage at its average rate since it (re)started."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._start: dict[str, tuple[float, float, float]] = {}    # stage → (t0, done0, total)

    def update(self, stage: str, done: float, total: float) -> float | None:
        now = self._clock()
        start = self._start.get(stage)
        if start is None or done < start[1] or total != start[2]:
            self._start[stage] = (now, done, total)
            return None
        t0, done0, _ = start
        if done >= total:
            return 0.0
        if now - t0 < ETA_MIN_S or done <= done0:
            return None
        return (total - done) * (now - t0) / (done - done0)


class StageJob:
    """``panocomp ARGV --progress-json`` as a child process. ``start()`` runs it; ``cancel()``
    sends SIGTERM (the stage stops at its next progress step; killed after ``kill_after_s``);
    ``wait()`` joins it. ``on_event(JobEvent)`` is called on the job's reader threads: it must
    be quick and thread-safe, and must not call :meth:`wait`."""

    def __init__(self, argv: Sequence[str], on_event: Callable[[JobEvent], None] | None = None,
                 name: str | None = None, cwd: str | os.PathLike | None = None, env: dict | None = None,
                 kill_after_s: float = KILL_AFTER_S, clock: Callable[[], float] = time.monotonic):
        argv = [str(a) for a in argv]
        if PROGRESS_FLAG not in argv:
            argv.append(PROGRESS_FLAG)
        self.argv = argv
        self.command = [sys.executable, "-m", "panocomp.app", *argv]
        self.name = name or (argv[0] if argv else "panocomp")
        self._on_event = on_event
        self._cwd, self._env = cwd, env
        self._kill_after = kill_after_s
        self._eta = StageEta(clock)
        self._lock = threading.Lock()          # state
        self._emit_lock = threading.Lock()     # one on_event call at a time, in order
        self._finished = threading.Event()
        self._state = QUEUED
        self._proc: subprocess.Popen | None = None
        self._threads: list[threading.Thread] = []
        self._cancel_requested = False
        self._timer: threading.Timer | None = None
        self._saw: str | None = None           # the worker's last word: done / error / cancelled
        self.result: dict | None = None
        self.error: str | None = None
        self.returncode: int | None = None
        self.progress: dict[str, JobEvent] = {}    # the latest progress event of each stage
        self._log: collections.deque[str] = collections.deque(maxlen=LOG_LINES)

    # -- state

    @property
    def state(self) -> str:
        return self._state

    @property
    def finished(self) -> bool:
        return self._finished.is_set()

    def log_lines(self) -> list[str]:
        """The last :data:`LOG_LINES` lines the worker printed (stdout logs and stderr)."""
        with self._lock:
            return list(self._log)

    def _emit(self, event: JobEvent) -> None:
        if self._on_event is None:
            return
        with self._emit_lock:
            try:
                self._on_event(event)
            except Exception:       # a listener's bug must not stop the reader (the job goes on)
                pass

    # -- control

    def start(self) -> "StageJob":
        """Start the worker (once); a job cancelled while queued stays cancelled."""
        with self._lock:
            if self._state != QUEUED:
                return self
            env = dict(os.environ if self._env is None else self._env, PYTHONIOENCODING="utf-8")
            try:
                self._proc = subprocess.Popen(
                    self.command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                    cwd=self._cwd, env=env, text=True, encoding="utf-8", errors="replace", bufsize=1,
                    start_new_session=os.name == "posix")
            except OSError as exc:
                self._state, self.error = FAILED, f"cannot start the worker: {exc}"
                self._finished.set()
                failed = True
            else:
                self._state, failed = RUNNING, False
        if failed:
            self._emit(JobEvent("state", FAILED, message=self.error))
            return self
        self._emit(JobEvent("state", RUNNING))
        err = threading.Thread(target=self._read_stderr, name=f"{self.name}-stderr", daemon=True)
        out = threading.Thread(target=self._read_stdout, args=(err,), name=f"{self.name}-stdout", daemon=True)
        self._threads = [out, err]
        err.start()
        out.start()
        return self

    def cancel(self) -> None:
        """Ask the worker to stop (SIGTERM), or drop a job not started yet. Returns at once."""
        with self._lock:
            state, proc = self._state, self._proc
            if state == QUEUED:
                self._state = CANCELLED
                self._finished.set()
            elif state == RUNNING and proc is not None and not self._cancel_requested:
                self._cancel_requested = True
            else:
                return
        if state == QUEUED:
            self._emit(JobEvent("state", CANCELLED))
            return
        try:
            if os.name == "posix":
                proc.send_signal(signal.SIGTERM)
            else:
                proc.terminate()
        except OSError:
            return                          # it has just exited
        self._timer = threading.Timer(self._kill_after, self._kill)
        self._timer.daemon = True
        self._timer.start()

    def _kill(self) -> None:
        proc = self._proc
        if proc is not None and proc.poll() is None:
            try:
                proc.kill()
            except OSError:
                pass

    def wait(self, timeout: float | None = None) -> str:
        """Block until the job has finished (or ``timeout`` s); its state then."""
        self._finished.wait(timeout)
        return self._state

    # -- reader threads

    def _read_stderr(self) -> None:
        for line in self._proc.stderr:
            text = line.rstrip("\r\n")
            with self._lock:
                self._log.append(text)
            self._emit(JobEvent("log", RUNNING, text=text, stream="stderr"))

    def _read_stdout(self, stderr_thread: threading.Thread) -> None:
        try:
            for line in self._proc.stdout:
                self._handle(parse_event(line))
        finally:
            stderr_thread.join()
            self.returncode = self._proc.wait()
            self._finish()

    def _handle(self, doc: dict) -> None:
        kind = doc.get("event")
        try:
            if kind == "progress":
                stage = str(doc.get("stage", ""))
                done, total = float(doc.get("done", 0)), float(doc.get("total", 0))
                ev = JobEvent("progress", RUNNING, stage=stage, done=done, total=total,
                              text=str(doc.get("text", "")), eta_s=self._eta.update(stage, done, total))
                with self._lock:
                    self.progress[stage] = ev
            elif kind == "done":
                result = doc.get("result")
                self.result, self._saw = result if isinstance(result, dict) else {}, "done"
                ev = JobEvent("done", RUNNING, result=self.result)
            elif kind == "error":
                self.error, self._saw = str(doc.get("message", "")), "error"
                ev = JobEvent("error", RUNNING, message=self.error)
            elif kind == "cancelled":
                self._saw = "cancelled"
                ev = JobEvent("cancelled", RUNNING)
            else:
                text = str(doc.get("text", doc))
                with self._lock:
                    self._log.append(text)
                ev = JobEvent("log", RUNNING, text=text)
        except (TypeError, ValueError):     # a malformed event: keep it as a log line
            ev = JobEvent("log", RUNNING, text=str(doc))
        self._emit(ev)

    def _finish(self) -> None:
        rc = self.returncode
        with self._lock:
            if self._saw == "cancelled" or rc == CANCELLED_EXIT or (self._cancel_requested and rc != 0):
                state = CANCELLED
            elif self._saw == "done" and rc == 0:
                state = DONE
            else:
                state = FAILED
                if not self.error:
                    last = next((ln for ln in reversed(self._log) if ln.strip()), "")
                    how = (f"was killed by signal {-rc}" if rc is not None and rc < 0
                           else f"stopped with exit code {rc}")
                    self.error = f"the {self.name} worker {how}" + (f": {last}" if last else "")
            self._state = state
        if self._timer is not None:
            self._timer.cancel()
        self._finished.set()
        self._emit(JobEvent("state", state, message=(self.error or "") if state == FAILED else ""))


def process_argv(project) -> list[str]:
    """The worker command (after ``python -m panocomp.app``) that brings every stale stage of the
    project up to date: ``panocomp process PROJECT --progress-json``."""
    return ["process", str(project.root), PROGRESS_FLAG]


def stale_stages(project) -> list[str]:
    """Which of ``proxy``, ``track`` (tracking + SfM) and ``light`` (ground, stabilisation, probes,
    key lights) ``panocomp process`` would run for the project's current settings, in that order;
    [] when everything is up to date. Hashes the video the first time (memoised in the cache);
    InputError when the video is missing."""
    cache = project_cache(project)
    stale = [] if cache.lookup(PROXY_STAGE, proxy_key(project)) is not None else [PROXY_STAGE]
    tkey = track_key(project)
    if cache.lookup(TRACK_STAGE, tkey) is None:
        return stale + [TRACK_STAGE, LIGHT_STAGE]
    if cache.lookup(LIGHT_STAGE, light_key(project, tkey)) is None:
        stale.append(LIGHT_STAGE)
    return stale
