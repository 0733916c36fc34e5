"""The scene outliner: the objects (visibility checkbox, rename by double-click), the key lights,
the ground plane and the probes of the shot. Its selection is the document's, both ways; Delete
removes the selected objects. Every change goes through the context (one undo step each)."""
from __future__ import annotations

from PySide6.QtCore import QSize, Qt, Signal
from PySide6.QtGui import QAction, QBrush, QColor, QFont, QKeySequence
from PySide6.QtWidgets import QAbstractItemView, QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget

from panocomp.app.pipeline import edits

from .document_binding import DocumentBinding
from .scene_info import SceneInfo, info_of, light_label
from .shot_loader import ShotLoader

ROLE_ID = Qt.UserRole + 1          # an object item's object id
ROLE_KIND = Qt.UserRole + 2        # "object" | "light" | "ground" | "probes" | "group"
_GROUPS = ("Objects", "Lights", "Ground plane", "Probes")


class Outliner(QWidget):
    """``tree`` (objectName "outliner_tree"); ``delete_action`` (Delete, while the tree has focus)."""

    object_activated = Signal(str)     # an object double-clicked on its icon column / Enter (frame it)

    def __init__(self, context, parent: QWidget | None = None):
        super().__init__(parent)
        self.setObjectName("outliner")
        self.setMinimumWidth(180)
        self.context = context
        self.info = SceneInfo()
        self._updating = False
        self.tree = QTreeWidget(self)
        self.tree.setObjectName("outliner_tree")
        self.tree.setHeaderHidden(True)
        self.tree.setSelectionMode(QAbstractItemView.ExtendedSelection)
        self.tree.setEditTriggers(QAbstractItemView.DoubleClicked | QAbstractItemView.EditKeyPressed)
        self.tree.setUniformRowHeights(True)
        self.tree.setIndentation(14)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.tree)

        self.groups: dict[str, QTreeWidgetItem] = {}
        bold = QFont(self.tree.font())
        bold.setBold(True)
        for name in _GROUPS:
            item = QTreeWidgetItem(self.tree, [name])
            item.setData(0, ROLE_KIND, "group")
            item.setFlags(Qt.ItemIsEnabled)
            item.setFont(0, bold)
            self.groups[name] = item
        self.tree.expandAll()

        self.delete_action = QAction("Delete", self)
        self.delete_action.setShortcuts([QKeySequence(Qt.Key_Delete), QKeySequence(Qt.Key_Backspace)])
        self.delete_action.setShortcutContext(Qt.WidgetWithChildrenShortcut)
        self.delete_action.triggered.connect(self.delete_selected)
        self.tree.addAction(self.delete_action)

        self.tree.itemChanged.connect(self._item_changed)
        self.tree.itemSelectionChanged.connect(self._tree_selection_changed)
        self.tree.itemActivated.connect(self._activated)
        self.loader = ShotLoader.shared(context)       # the results, read off the UI thread
        self.loader.loaded.connect(lambda _bundle: self._results_changed())
        self._binding = DocumentBinding(context, self, {
            "object_added": self._object_added, "object_removed": self._object_removed,
            "object_changed": self._object_changed, "selection_changed": self._document_selection,
        }, on_document=self._document_replaced)

    def sizeHint(self):
        return QSize(240, 320)

    # -- the tree from the document ------------------------------------------------------------

    @property
    def document(self):
        return self.context.document

    def object_item(self, object_id: str) -> QTreeWidgetItem | None:
        group = self.groups["Objects"]
        for i in range(group.childCount()):
            if group.child(i).data(0, ROLE_ID) == object_id:
                return group.child(i)
        return None

    def _fill_object(self, item: QTreeWidgetItem, obj) -> None:
        self._updating = True
        try:
            item.setText(0, obj.name or obj.id)
            item.setCheckState(0, Qt.Checked if obj.visible else Qt.Unchecked)
            item.setToolTip(0, f"{obj.name or obj.id} — {obj.asset}"
                               + (f" · {len(obj.keyframes)} keyframes" if obj.keyframes else ""))
            item.setForeground(0, QBrush() if obj.visible else QBrush(QColor(140, 140, 140)))
        finally:
            self._updating = False

    def _new_object_item(self, obj, index: int | None = None) -> QTreeWidgetItem:
        item = QTreeWidgetItem()
        item.setData(0, ROLE_ID, obj.id)
        item.setData(0, ROLE_KIND, "object")
        item.setFlags(Qt.ItemIsEnabled | Qt.ItemIsSelectable | Qt.ItemIsEditable | Qt.ItemIsUserCheckable)
        group = self.groups["Objects"]
        self._updating = True
        try:
            if index is None:
                group.addChild(item)
            else:
                group.insertChild(index, item)
        finally:
            self._updating = False
        self._fill_object(item, obj)
        return item

    def _document_replaced(self, doc) -> None:
        group = self.groups["Objects"]
        self._updating = True
        try:
            group.takeChildren()
        finally:
            self._updating = False
        for obj in ([] if doc is None else doc.objects):
            self._new_object_item(obj)
        self._refresh_counts()
        self._results_changed()
        self._document_selection(() if doc is None else doc.selection)

    def _object_added(self, object_id: str) -> None:
        doc = self.document
        if self.object_item(object_id) is None:
            self._new_object_item(doc.object(object_id), doc.index_of(object_id))
        self._refresh_counts()

    def _object_removed(self, object_id: str) -> None:
        item = self.object_item(object_id)
        if item is not None:
            self._updating = True
            try:
                self.groups["Objects"].removeChild(item)
            finally:
                self._updating = False
        self._refresh_counts()

    def _object_changed(self, object_id: str, fields: tuple) -> None:
        item = self.object_item(object_id)
        if item is not None and set(fields) & {"name", "visible", "asset", "keyframes"}:
            self._fill_object(item, self.document.object(object_id))

    def _results_changed(self) -> None:
        """Show the lights and the ground of the loader's bundle (nothing yet while it reads)."""
        doc = self.document
        self.info = info_of(self.loader.bundle, doc)
        lights = self.groups["Lights"]
        lights.takeChildren()
        for i, lt in enumerate(self.info.lights):
            item = QTreeWidgetItem(lights, [light_label(lt)])
            item.setData(0, ROLE_KIND, "light")
            item.setData(0, ROLE_ID, i)
            item.setFlags(Qt.ItemIsEnabled)
            item.setToolTip(0, f"key light {i + 1} ({lt.get('source', self.info.lights_source)})")
        if not self.info.lights:
            self._placeholder(lights, "none" if doc is not None and self.info.world is not None
                              else "not processed yet")
        ground = self.groups["Ground plane"]
        ground.takeChildren()
        if self.info.ground_y is not None:
            y = float(self.info.to_user(self.info.ground_y))
            text = f"floor at y = {y:.3g} m" if self.info.metric else f"floor at y = {y:.3g} ({self.info.units})"
            item = QTreeWidgetItem(ground, [text])
            item.setToolTip(0, "the levelled world's ground plane, from the light stage (ground.json)")
            item.setData(0, ROLE_KIND, "ground")
            item.setFlags(Qt.ItemIsEnabled)
        else:
            self._placeholder(ground, "not found yet" if self.info.world is not None else "not processed yet")
        probes = self.groups["Probes"]
        probes.takeChildren()
        probes.setText(0, "Probes" if self.info.probes is None else f"Probes ({self.info.probes})")
        if self.info.probes is None:
            self._placeholder(probes, "not built yet")
        self._refresh_counts()
        self.tree.expandAll()

    def _placeholder(self, parent: QTreeWidgetItem, text: str) -> None:
        item = QTreeWidgetItem(parent, [text])
        item.setFlags(Qt.NoItemFlags)
        item.setForeground(0, QBrush(QColor(130, 130, 130)))
        font = QFont(self.tree.font())
        font.setItalic(True)
        item.setFont(0, font)

    def _refresh_counts(self) -> None:
        n = self.groups["Objects"].childCount()
        self.groups["Objects"].setText(0, f"Objects ({n})")
        self.groups["Lights"].setText(0, f"Lights ({len(self.info.lights)})" if self.info.lights else "Lights")

    # -- selection, both ways -------------------------------------------------------------------

    def selected_ids(self) -> list[str]:
        return [it.data(0, ROLE_ID) for it in self.tree.selectedItems() if it.data(0, ROLE_KIND) == "object"]

    def _document_selection(self, ids: tuple) -> None:
        if self.selected_ids() == list(ids):
            return
        self._updating = True
        try:
            self.tree.clearSelection()
            for i in ids:
                item = self.object_item(i)
                if item is not None:
                    item.setSelected(True)
            if ids and (item := self.object_item(ids[-1])) is not None:
                self.tree.scrollToItem(item)
        finally:
            self._updating = False

    def _tree_selection_changed(self) -> None:
        if self._updating or self.document is None:
            return
        self.document.select(self.selected_ids())

    def _activated(self, item: QTreeWidgetItem, column: int) -> None:
        if item.data(0, ROLE_KIND) == "object":
            self.object_activated.emit(item.data(0, ROLE_ID))

    # -- edits ----------------------------------------------------------------------------------

    def _item_changed(self, item: QTreeWidgetItem, column: int) -> None:
        if self._updating or item.data(0, ROLE_KIND) != "object" or self.document is None:
            return
        object_id = item.data(0, ROLE_ID)
        doc = self.document
        obj = doc.object(object_id)
        visible = item.checkState(0) == Qt.Checked
        text = item.text(0).strip()
        if visible != obj.visible:
            self.context.attempt(lambda: edits.set_fields(
                doc, object_id, f"{'Show' if visible else 'Hide'} {obj.name or obj.id}", visible=visible))
        elif text != (obj.name or obj.id):
            if not text:
                self.context.error.emit("an object's name must not be empty")
            else:
                self.context.attempt(lambda: edits.set_fields(
                    doc, object_id, f"Rename {obj.name or obj.id} to {text}", name=text))
        self._fill_object(item, doc.object(object_id))       # a refused edit shows the real state

    def rename(self, object_id: str, name: str) -> bool:
        """What a double-click and typing does (tests, scripts)."""
        item = self.object_item(object_id)
        if item is None:
            return False
        before = self.document.object(object_id).name
        item.setText(0, name)
        return self.document.object(object_id).name != before

    def delete_selected(self) -> None:
        ids = self.selected_ids()
        if ids and self.document is not None:
            doc = self.document
            self.context.attempt(lambda: edits.remove(doc, ids))


__all__ = ["Outliner"]
