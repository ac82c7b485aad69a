import sys
from pathlib import Path

# Let tests import their shared helpers (tests/physics_helpers.py) by name.
sys.path.insert(0, str(Path(__file__).parent))
