"""Where slipguard finds the real BioTac recordings (read in place, never copied)."""

from __future__ import annotations

import os
from pathlib import Path

ENV_REAL_DATA = "SLIPGUARD_REAL_DATA"


def real_data_dir() -> Path:
    """`$SLIPGUARD_REAL_DATA`, else `../shared/data/real` beside the checkout or the cwd."""
    if env := os.environ.get(ENV_REAL_DATA):
        return Path(env)
    checkout = Path(__file__).resolve().parents[2]  # shared/data/paths.py -> the checkout
    for base in (checkout, Path.cwd()):
        candidate = base.parent / "shared" / "data" / "real"
        if candidate.is_dir():
            return candidate
    return checkout.parent / "shared" / "data" / "real"
