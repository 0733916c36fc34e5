"""A panel's handlers on the open document's psygnal signals, moved to the new document when
the context's ``document_changed`` fires (New / Open / Recover) and dropped when the panel is
deleted: panels never keep a dead document alive, and a dead widget is never called."""
from __future__ import annotations

from typing import Callable


class DocumentBinding:
    """``handlers``: signal name of SceneDocument → callable. ``on_document(doc)`` runs after each
    rebind (also for the document open at construction, and for None). A plain object (not a
    QObject), so the owner's ``destroyed`` can still call it while the owner is being deleted."""

    def __init__(self, context, owner, handlers: dict[str, Callable], on_document: Callable | None = None):
        self.context, self.handlers, self.on_document = context, dict(handlers), on_document
        self.document = None
        context.document_changed.connect(self._rebind)
        owner.destroyed.connect(self._drop)
        self._rebind(context.document)

    def _connect(self, doc, connect: bool) -> None:
        for name, handler in self.handlers.items():
            signal = getattr(doc, name)
            if connect:
                signal.connect(handler)
            else:
                try:
                    signal.disconnect(handler)
                except (ValueError, RuntimeError):
                    pass

    def _rebind(self, doc) -> None:
        if self.document is not None:
            self._connect(self.document, False)
        self.document = doc
        if doc is not None:
            self._connect(doc, True)
        if self.on_document is not None:
            self.on_document(doc)

    def _drop(self, *_):
        if self.document is not None:
            self._connect(self.document, False)
            self.document = None
        self.on_document = None
        try:
            self.context.document_changed.disconnect(self._rebind)
        except (RuntimeError, TypeError):
            pass
