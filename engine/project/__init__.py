"""A project folder: ``project.json`` (the scene and settings) and ``cache/`` (stage outputs).

Imports neither Qt nor engine.video, so the CLI and headless stages load it cheaply.
"""
from .cache import StageCache, cache_key, canonical_json, fingerprint_file
from .project_file import (
    SCHEMA_VERSION,
    Keyframe,
    Project,
    SceneObject,
    Settings,
    create_project,
    load_project,
    restore_backup,
    save_project,
)

__all__ = [
    "SCHEMA_VERSION", "Keyframe", "Project", "SceneObject", "Settings", "create_project",
    "load_project", "restore_backup", "save_project",
    "StageCache", "cache_key", "canonical_json", "fingerprint_file",
]
