"""The docs tooling lives in docs/_ext (beside the Sphinx configuration that loads it); make it
importable for the traceability tests. Its modules used here do not import Sphinx."""

from __future__ import annotations

import sys
from pathlib import Path

EXT = Path(__file__).resolve().parents[2] / "docs" / "_ext"
if str(EXT) not in sys.path:
    sys.path.insert(0, str(EXT))
