"""Make ``viploco`` importable from a source checkout that is not pip-installed."""

import importlib.util
import sys
from pathlib import Path

if importlib.util.find_spec("viploco") is None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))
