"""The PySide6 editor: panels, viewport and dialogs over the Qt-free document
(app.pipeline.document) and the engine's one renderer. The only package that imports Qt."""
