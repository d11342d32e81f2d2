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


def dev_problem(name: str):
    """The dev subset's problem ``name`` as an `fesd.mpcc.Mpcc`; skips the test
    when the subset, or that problem in it, is not there."""
    import pytest

    from fesd.mpcc import load_nosbench

    problems = nosbench_problems()
    if problems is None:
        pytest.skip(MISSING)
    path = next(problems.glob(f"{name}.json*"), None)
    if path is None:
        pytest.skip(f"{name} is not in the dev subset")
    return load_nosbench(path)
