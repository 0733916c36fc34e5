"""The progress/cancel protocol every long stage shares (CLI: tqdm bar, editor: Qt signals).

A stage takes ``progress: Progress | None`` and calls ``progress.update(done, total, text)``;
``update`` raises :class:`Cancelled` once ``cancel()`` was called, so a stage stops at its next
step and never writes a half result (outputs are written to temp files and renamed at the end).
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Callable, TextIO

from .errors import Cancelled

Listener = Callable[[str, float, float, str], None]
LOG_INTERVAL_S = 5.0   # seconds between a stage's progress lines when stderr is not a terminal


class Progress:
    """Reports ``(stage, done, total, text)`` to listeners; thread-safe cancel."""

    def __init__(self, listener: Listener | None = None, stage: str = ""):
        self._listener = listener
        self._cancel = threading.Event()
        self.stage = stage

    def sub(self, stage: str) -> "Progress":
        """A view of the same progress for a named sub-stage sharing the cancel flag."""
        child = Progress(self._listener, stage)
        child._cancel = self._cancel
        return child

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def check(self) -> None:
        if self._cancel.is_set():
            raise Cancelled(f"{self.stage or 'task'} cancelled")

    def update(self, done: float, total: float, text: str = "") -> None:
        self.check()
        if self._listener is not None:
            self._listener(self.stage, float(done), float(total), text)


def report(progress: Progress | None, done: float, total: float, text: str = "") -> None:
    """``progress.update`` that tolerates ``None`` (stages may run without a listener)."""
    if progress is not None:
        progress.update(done, total, text)


class TqdmListener:
    """The command line's face of :class:`Progress`: one tqdm bar per stage on a terminal; on
    anything else (a log file, a pipe, CI) a plain line per stage every ``interval`` seconds and
    when it ends (``track: 40 % (120/300) tracking``), not hundreds of bar redraws."""

    def __init__(self, disable: bool = False, stream: TextIO | None = None,
                 interval: float = LOG_INTERVAL_S, clock: Callable[[], float] = time.monotonic):
        self._bars: dict[str, object] = {}
        self._logged: dict[str, float] = {}      # stage → when its last line was printed
        self._disable = disable
        self._stream = stream
        self._interval = interval
        self._clock = clock

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def __call__(self, stage: str, done: float, total: float, text: str) -> None:
        if self._disable:
            return
        isatty = getattr(self.stream, "isatty", None)
        if isatty is not None and isatty():
            self._draw(stage, done, total, text)
        else:
            self._log(stage, done, total, text)

    def _draw(self, stage: str, done: float, total: float, text: str) -> None:
        from tqdm import tqdm

        bar = self._bars.get(stage)
        if bar is None:
            bar = tqdm(total=total, desc=stage or "working", unit="", leave=False,
                       dynamic_ncols=True, file=self.stream)
            self._bars[stage] = bar
        bar.total = total
        bar.n = done
        if text:
            bar.set_postfix_str(text, refresh=False)
        bar.refresh()
        if done >= total:
            bar.close()
            del self._bars[stage]

    def _log(self, stage: str, done: float, total: float, text: str) -> None:
        now = self._clock()
        finished = done >= total
        last = self._logged.get(stage)
        if last is not None and now - last < self._interval and not finished:
            return
        print(progress_line(stage, done, total, text), file=self.stream, flush=True)
        if finished:
            self._logged.pop(stage, None)
        else:
            self._logged[stage] = now

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()
        self._bars.clear()
        self._logged.clear()


def progress_line(stage: str, done: float, total: float, text: str = "") -> str:
    """``track: 40 % (120/300) tracking``: one stage's progress as a line of a log."""
    count = f"{_number(done)}/{_number(total)}"
    head = f"{stage or 'working'}: " + (f"{100.0 * done / total:.0f} % ({count})" if total > 0 else count)
    return f"{head} {text}" if text else head


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:.3g}"


# --- the worker protocol: one JSON object per line -------------------------------------------------

JSON_INTERVAL_S = 0.1   # seconds between one stage's progress lines (first and last always go out)


def json_event(event: str, **fields) -> str:
    """One line of the worker protocol: ``{"event": EVENT, ...}`` (no newline)."""
    import json

    return json.dumps({"event": event, **fields}, ensure_ascii=False, default=str)


def parse_event(line: str) -> dict:
    """A line of a worker's stdout as an event; anything that is not one (a stray print, a
    library's warning) becomes ``{"event": "log", "text": line}``."""
    import json

    text = line.rstrip("\r\n")
    try:
        doc = json.loads(text)
    except ValueError:
        doc = None
    if isinstance(doc, dict) and isinstance(doc.get("event"), str):
        return doc
    return {"event": "log", "text": text}


class JsonListener:
    """The worker face of :class:`Progress` (``--progress-json``): ``progress`` events, throttled
    to one per stage every ``interval`` s, and ``log`` / ``done`` / ``error`` / ``cancelled``
    lines, written whole under a lock (stages report from several threads). ``cancel_event`` is
    the process's cancel flag (set by SIGTERM / SIGINT): every :meth:`progress` shares it."""

    def __init__(self, stream: TextIO, interval: float = JSON_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic):
        self._stream = stream
        self._interval = interval
        self._clock = clock
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, float]] = {}     # stage → (when, done) of its last line
        self.cancel_event = threading.Event()

    def progress(self, stage: str = "") -> Progress:
        """A Progress reporting here and cancelled by this listener's cancel flag."""
        p = Progress(self, stage)
        p._cancel = self.cancel_event
        return p

    def __call__(self, stage: str, done: float, total: float, text: str) -> None:
        line = json_event("progress", stage=stage, done=done, total=total, text=text) + "\n"
        with self._lock:
            now = self._clock()
            last = self._last.get(stage)
            if last is not None and now - last[0] < self._interval and last[1] <= done < total:
                return
            self._last[stage] = (now, done)
            self._write(line)

    def emit(self, event: str, **fields) -> None:
        line = json_event(event, **fields) + "\n"
        with self._lock:
            self._write(line)

    def _write(self, line: str) -> None:
        self._stream.write(line)
        self._stream.flush()

    def log(self, text: str) -> None:
        self.emit("log", text=text)

    def close(self) -> None:
        """End of one stage's reporting (the commands call it); the protocol goes on."""
        with self._lock:
            self._last.clear()
