"""What every part of the editor shares: the open document, its undo stack, and a place to say
things to the user. Panels take an :class:`EditorContext` and rebind when ``document_changed``
fires (New / Open / Recover replace the document)."""
from __future__ import annotations

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QUndoStack

from panocomp.engine.errors import InputError, UsageError

from .undo import EditCommand


class EditorContext(QObject):
    """``document``: the :class:`~panocomp.app.pipeline.document.SceneDocument` being edited (None
    before a project is open). ``push(edit)`` is how every edit reaches it."""

    document_changed = Signal(object)     # the new SceneDocument (or None)
    status_message = Signal(str)          # one line for the status bar
    error = Signal(str)                   # a user-facing error line (shown, never a traceback)

    def __init__(self, document=None, parent: QObject | None = None):
        super().__init__(parent)
        self.document = document
        self.undo_stack = QUndoStack(self)
        self._shared: dict[type, object] = {}

    def shared(self, kind):
        """The one ``kind(self)`` of this context (made on first use): the playback, the results
        reader — services every panel uses, never two."""
        if kind not in self._shared:
            self._shared[kind] = kind(self)
        return self._shared[kind]

    def set_document(self, document) -> None:
        self.document = document
        self.undo_stack.clear()
        self.undo_stack.setClean()
        self.document_changed.emit(document)

    def push(self, edit) -> bool:
        """Apply ``edit`` as one undo step; False (and the reason shown) when it cannot be made."""
        if edit is None or self.document is None:
            return False
        self.undo_stack.push(EditCommand(self.document, edit))
        return True

    def attempt(self, build) -> bool:
        """``push(build())``, with a bad edit (InputError / UsageError from a builder of
        :mod:`panocomp.app.pipeline.edits`) reported as one line instead of raised."""
        try:
            edit = build()
        except (InputError, UsageError) as exc:
            self.error.emit(str(exc))
            return False
        return self.push(edit)
