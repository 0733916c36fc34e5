"""The open document's stage results read on a background thread (``shot_bundle.read_bundle``),
so that opening a project or a Process finishing never stalls the UI: the viewport and the panels
take the bundle when ``loaded`` fires (queued to the UI thread) and keep showing what they had
until then. Only the newest request counts; requests made while a read runs are coalesced into one
more read after it."""
from __future__ import annotations

import threading

from PySide6.QtCore import QObject, Qt, Signal

from .document_binding import DocumentBinding
from .shot_bundle import ShotBundle, read_bundle


class ShotLoader(QObject):
    """``loaded(bundle)``: the current document's results, read (UI thread). ``bundle``: the last
    one (None before the first read of this document). ``ShotLoader.shared(context)``: the one the
    window's parts share."""

    loaded = Signal(object)
    _read = Signal(int, object)               # from the reading thread, queued to ours

    def __init__(self, context, parent: QObject | None = None):
        super().__init__(parent if parent is not None else context)
        self.context = context
        self.bundle: ShotBundle | None = None
        self._generation = 0
        self._running = False
        self._again: tuple | None = None      # (generation, project, objects, after_settings) wanted next
        self._read.connect(self._on_read, Qt.QueuedConnection)
        self._binding = DocumentBinding(context, self, {
            "results_changed": self.reload, "settings_changed": lambda _keys: self.reload(after_settings=True),
        }, on_document=self._document_replaced)

    @classmethod
    def shared(cls, context) -> "ShotLoader":
        """The context's results reader (made on first use)."""
        return context.shared(cls)

    @property
    def busy(self) -> bool:
        """A read is running or waiting (the bundle may be about to change)."""
        return self._running or self._again is not None

    def _document_replaced(self, doc) -> None:
        self.bundle = None
        self.reload()

    def reload(self, after_settings: bool = False) -> None:
        """Read the current document's results again (a stage finished, the settings changed)."""
        self._generation += 1
        doc = self.context.document
        request = (self._generation, None if doc is None else doc.project,
                   () if doc is None else tuple(doc.objects), after_settings)
        if self._running:
            self._again = request
            return
        self._start(request)

    def _start(self, request) -> None:
        self._running = True
        threading.Thread(target=self._work, args=request, name="shot-loader", daemon=True).start()

    def _work(self, generation, project, objects, after_settings) -> None:       # the reading thread
        try:
            bundle = read_bundle(project, objects, after_settings)
        except Exception as exc:   # noqa: BLE001 - a failed read shows as "cannot read", never a crash
            bundle = ShotBundle(project=project, error=f"Cannot read the processing results: {exc}",
                                after_settings=after_settings)
        try:
            self._read.emit(generation, bundle)
        except RuntimeError:       # the loader went with its window
            pass

    def _on_read(self, generation: int, bundle: ShotBundle) -> None:
        self._running = False
        if self._again is not None:
            request, self._again = self._again, None
            self._start(request)
            return
        if generation != self._generation:
            return
        doc = self.context.document
        if doc is None or bundle.project is not doc.project:
            return
        self.bundle = bundle
        self.loaded.emit(bundle)


__all__ = ["ShotLoader"]
