import sys
from pathlib import Path

# tests import shared synthetic-data helpers from each other (test_sfm_*.py)
sys.path.insert(0, str(Path(__file__).parent))


import pytest  # noqa: E402


@pytest.fixture(scope="module")
def mp4(tmp_path_factory) -> Path:
    """A 40-frame 128×64 H.264 clip whose frames carry their index (test_video.pattern)."""
    from panocomp.engine.video import VideoWriter
    from test_video import pattern

    path = tmp_path_factory.mktemp("v") / "clip.mp4"
    with VideoWriter(path, 128, 64, 30, preset="fast") as w:
        for i in range(40):
            w.write(pattern(i))
    return path
