"""The `training` package lives beside `m3pdsl`, at the repository root: make it importable
however pytest is started (from the root or elsewhere)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
