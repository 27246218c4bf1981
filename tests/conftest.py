"""Shared fixtures: the quick dataset and the demo's model registry, made once per test run.

Both are read-only for the tests that use them (a test that writes makes its own copy). Markers
(registered in pyproject): `stack` starts the services as processes, `realtime` runs them on
the wall clock, `slow` takes minutes; `pytest -m "not stack and not realtime"` is the inner loop.
Tests that read the real recordings skip with a one-line reason where ../shared/data/real is
absent, unless SLIPGUARD_REQUIRE_REAL_DATA=1 (CI) makes that a failure.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from slipguard.config.files import QUICK_COLLECT
from slipguard.data.paths import real_data_dir
from slipguard.experiments.collect import collect

REQUIRE_REAL = "SLIPGUARD_REQUIRE_REAL_DATA"


@pytest.fixture(scope="session")
def quick_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`slipguard collect --quick` (seed 0): 12 trials of three objects."""
    out = tmp_path_factory.mktemp("quick") / "dataset"
    collect(out, seed=0, config=QUICK_COLLECT, workers=2, progress=False)
    return out


@pytest.fixture(scope="session")
def quick_registry(quick_dataset: Path) -> Path:
    """The demo's two models (QUICK_TRAIN, trained on `quick_dataset`), in their registry."""
    from slipguard.tools.demo import prepare

    return prepare(quick_dataset.parent, QUICK_COLLECT)  # finds the dataset there; trains once


@pytest.fixture(scope="session")
def real_root() -> Path:
    """The real recordings, or a skip naming where they were looked for (a failure in CI)."""
    root = real_data_dir()
    if not root.is_dir():
        why = f"the real BioTac recordings are not at {root} (set SLIPGUARD_REAL_DATA)"
        if os.environ.get(REQUIRE_REAL) == "1":
            pytest.fail(f"{why}; {REQUIRE_REAL}=1 requires them")
        pytest.skip(why)
    return root
