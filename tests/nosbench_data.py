"""Where the tests find the NOSBENCH development subset (or learn that it is absent)."""

from __future__ import annotations

import os
from pathlib import Path

#: Why data tests skip when the subset is not found.
MISSING = "NOSBENCH dev subset not found (set FESD_NOSBENCH_DIR, or ../shared/nosbench-dev)"


def nosbench_problems() -> Path | None:
    """The problem directory: ``$FESD_NOSBENCH_DIR``, or ``../shared/nosbench-dev``
    beside the repository."""
    candidates = []
    if os.environ.get("FESD_NOSBENCH_DIR"):
        candidates.append(Path(os.environ["FESD_NOSBENCH_DIR"]))
    candidates.append(Path(__file__).resolve().parents[2] / "shared" / "nosbench-dev")
    for base in candidates:
        for d in (base / "problems", base):
            if d.is_dir() and any(d.glob("*.json*")):
                return d
    return None
