"""A project folder: ``project.json`` (the scene and settings) and ``cache/`` (stage outputs).

:mod:`.model` declares the document, :mod:`.storage` reads and writes it, :mod:`.cache` holds
the stage outputs. Imports neither Qt nor engine.video, so the CLI and headless stages load it
cheaply.
"""
from .cache import StageCache, cache_key, canonical_json, fingerprint_file
from .model import (
    ITM_METHODS,
    LEVEL_MODES,
    SCHEMA_VERSION,
    Animation,
    ExportSettings,
    Keyframe,
    Material,
    PerspectiveView,
    SceneObject,
    Settings,
)
from ..schema import validated
from .storage import Project, create_project, load_project, restore_backup, save_project

__all__ = [
    "ITM_METHODS", "LEVEL_MODES", "SCHEMA_VERSION",
    "Animation", "ExportSettings", "Keyframe", "Material", "PerspectiveView", "SceneObject",
    "Settings", "validated",
    "Project", "create_project", "load_project", "restore_backup", "save_project",
    "StageCache", "cache_key", "canonical_json", "fingerprint_file",
]
