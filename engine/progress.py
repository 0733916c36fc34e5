"""The progress/cancel protocol every long stage shares (CLI: tqdm bar, editor: Qt signals).

A stage takes ``progress: Progress | None`` and calls ``progress.update(done, total, text)``;
``update`` raises :class:`Cancelled` once ``cancel()`` was called, so a stage stops at its next
step and never writes a half result (outputs are written to temp files and renamed at the end).
"""
from __future__ import annotations

import threading
from typing import Callable

from .errors import Cancelled

Listener = Callable[[str, float, float, str], None]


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
    """Shows one tqdm bar per stage on stderr (the command line's face of :class:`Progress`)."""

    def __init__(self, disable: bool = False):
        self._bars: dict[str, object] = {}
        self._disable = disable

    def __call__(self, stage: str, done: float, total: float, text: str) -> None:
        from tqdm import tqdm

        bar = self._bars.get(stage)
        if bar is None:
            bar = tqdm(total=total, desc=stage or "working", unit="", leave=False,
                       disable=self._disable, dynamic_ncols=True)
            self._bars[stage] = bar
        bar.total = total
        bar.n = done
        if text:
            bar.set_postfix_str(text, refresh=False)
        bar.refresh()
        if done >= total:
            bar.close()
            del self._bars[stage]

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()
        self._bars.clear()
