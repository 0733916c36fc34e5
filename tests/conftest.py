import sys
from pathlib import Path

# tests import shared synthetic-data helpers from each other (test_sfm_*.py)
sys.path.insert(0, str(Path(__file__).parent))
