"""``--progress-json``: a long subcommand run as a worker process (the editor's, app.pipeline.jobs).

stdout then carries nothing but the protocol, one JSON object per line (engine.progress.json_event):
``progress`` (stage, done, total, text), ``log`` (whatever the command prints), and as the last
line exactly one of ``done`` (result), ``error`` (the one-line message) or ``cancelled``. Writes of C
libraries to file descriptor 1 go to stderr instead, so they cannot break a line. SIGTERM or SIGINT
sets the cancel flag: the stage stops at its next progress step (engine.progress.Cancelled; its cache
entry is never half-written) and the process exits with 130; a second signal interrupts at once.
"""
from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
from typing import Callable, Iterator

from panocomp.engine.progress import JsonListener

FLAG = "--progress-json"
WORKER_COMMANDS = ("process", "light", "track", "export", "stabilise", "synth", "demo")
CANCELLED_EXIT = 130


def add_flag(choices: dict) -> None:
    """Give every long subcommand (those of :data:`WORKER_COMMANDS` the parser has) the flag."""
    for name in WORKER_COMMANDS:
        if name in choices:
            choices[name].add_argument(FLAG, action="store_true",
                                       help="worker mode: progress and result as JSON lines on stdout; "
                                            "SIGTERM cancels (exit 130)")


class _LogLines(io.TextIOBase):
    """``sys.stdout`` in worker mode: every line printed becomes a ``log`` event."""

    def __init__(self, listener: JsonListener):
        self._listener = listener
        self._partial = ""

    def writable(self) -> bool:
        return True

    @property
    def encoding(self) -> str:
        return "utf-8"

    def write(self, text: str) -> int:
        lines = (self._partial + text).split("\n")
        self._partial = lines.pop()
        for line in lines:
            self._listener.log(line)
        return len(text)

    def drain(self) -> None:
        if self._partial:
            self._listener.log(self._partial)
            self._partial = ""


def _fileno(stream) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError):
        return None


@contextlib.contextmanager
def worker_io() -> Iterator[JsonListener]:
    """The protocol's listener on the real stdout; ``sys.stdout`` turned into log events, fd 1 onto
    stderr, SIGTERM / SIGINT onto the listener's cancel flag; everything restored on exit."""
    real = sys.stdout
    fd = _fileno(real)
    saved = None
    if fd is not None:
        real.flush()
        saved = os.dup(fd)
        stream = os.fdopen(os.dup(fd), "w", encoding="utf-8", errors="replace")
        err = _fileno(sys.stderr)
        if err is not None:
            os.dup2(err, fd)
    else:                               # not a real file (an in-process test's capture): write to it
        stream = real
    listener = JsonListener(stream)
    lines = _LogLines(listener)
    sys.stdout = lines
    previous = _install_signals(listener)
    try:
        yield listener
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        with contextlib.suppress(OSError, ValueError):
            lines.drain()
        sys.stdout = real
        if saved is not None:
            os.dup2(saved, fd)
            os.close(saved)
            with contextlib.suppress(OSError):
                stream.close()


def _install_signals(listener: JsonListener) -> dict:
    """First SIGTERM / SIGINT: cancel at the next progress step; a second one: stop at once."""
    def handler(signum, frame):
        if listener.cancel_event.is_set():
            raise KeyboardInterrupt
        listener.cancel_event.set()     # no write here: the main thread may hold the stream's lock

    previous = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            previous[sig] = signal.signal(sig, handler)
        except ValueError:              # not the main thread: no signals, cancel() still works
            break
    return previous


def run_worker(args, run: Callable) -> int:
    """``run(args)`` (app.cli.main.run_command: its (exit code, kind, message)) under the protocol."""
    with worker_io() as listener:
        args.json_progress = listener
        code, kind, message = run(args)
        try:
            if kind == "cancelled":
                listener.emit("cancelled")
                return CANCELLED_EXIT
            if kind == "ok":
                listener.emit("done", result={"command": args.command, "exit_code": code})
            elif kind is not None:
                listener.emit("error", message=message if kind == "error" else f"{kind}: {message}")
        except OSError:                 # the reader went away (BrokenPipe): nobody to tell
            pass
        return code
