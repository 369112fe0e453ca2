"""pytest collects the benchmarks' doctests; their modules import each other by name, as when run as scripts."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
