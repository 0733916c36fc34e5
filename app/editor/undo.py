"""The editor's undo steps: a QUndoCommand around each :mod:`panocomp.app.pipeline.edits` value,
so the Qt undo stack (menus, Ctrl+Z / Ctrl+Shift+Z, the history) drives the Qt-free document."""
from __future__ import annotations

import zlib

from PySide6.QtGui import QUndoCommand


class EditCommand(QUndoCommand):
    """One undo step. The first redo (QUndoStack.push calls it) applies the edit; a whole drag
    (edits with the same ``merge_key``) merges into one step."""

    def __init__(self, document, edit):
        super().__init__(edit.text or type(edit).__name__)
        self.document, self.edit = document, edit

    def redo(self) -> None:
        self.document.apply(self.edit)

    def undo(self) -> None:
        self.document.revert(self.edit)

    def id(self) -> int:
        key = getattr(self.edit, "merge_key", None)
        return -1 if key is None else zlib.crc32(key.encode()) & 0x7FFFFFFF

    def mergeWith(self, other: QUndoCommand) -> bool:
        merge = getattr(self.edit, "merge", None)
        return (isinstance(other, EditCommand) and merge is not None and other.document is self.document
                and merge(other.edit))
