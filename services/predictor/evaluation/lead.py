"""Lead time: how many frames before the true onset of sliding a model first says "slip".

The measure that tells prediction from detection (issue 13). On a trial with a slip onset
(`slip_onset`, the skin's true sliding in simulation) that follows static contact, the model's
answers are read from the
start of its *window*: the contact frames labelled static right before the onset (the
approach), but no earlier than the model's horizon tau_f before it. The lead is the onset minus
the first frame from the window on that the model says slip: positive = ahead of the slip, 0 =
at its first frame, negative = late; so it is at most tau_f (a detector leads by 0 at best). A
model that never says slip has no lead (a miss). A "slip" said before the window is a false
alarm at the model's horizon: those are the false positives of the frame scores, counted there,
not a lead (a model that says slip all the time would otherwise lead by the whole approach).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slipguard.constants import LABEL_STATIC

NEVER = -999  # a stored lead of a trial the model never said slip on (JSON has no None in ints)


def approach_start(label: np.ndarray, onset: int) -> int:
    """First frame of the run of static frames that ends at `onset` (= onset if none)."""
    static = np.asarray(label[:onset]) == LABEL_STATIC
    broken = np.flatnonzero(~static)
    return int(broken[-1] + 1) if len(broken) else 0


def window_start(label: np.ndarray, onset: int, horizon: int) -> int:
    """Where the answers to an onset are read from: the approach, at most `horizon` frames."""
    return max(approach_start(label, onset), onset - horizon)


def lead_frames(said: np.ndarray, label: np.ndarray, onset: int, horizon: int) -> int | None:
    """Onset minus the first frame (from the window on) said slip; None if never said."""
    start = window_start(label, onset, horizon)
    hits = np.flatnonzero(np.asarray(said, bool)[start:])
    return None if not len(hits) else int(onset - (start + hits[0]))


@dataclass(frozen=True)
class LeadSummary:
    """Leads of many trials (frames): quartiles of the trials answered, and the misses."""

    n: int  # trials with an onset
    missed: int  # of them, never said slip
    median: float
    q1: float
    q3: float
    ahead: float  # fraction of the answered trials with lead > 0
    approach: float  # median window length (frames): the most a lead can be

    def as_dict(self) -> dict[str, float]:
        return {f"lead_{k}": v for k, v in self.__dict__.items()}


def summarize(leads: Sequence[int | None], approaches: Sequence[int]) -> LeadSummary:
    """Median and quartiles of the answered leads; NaN when no trial was answered."""
    got = np.array([x for x in leads if x is not None], float)
    q1, med, q3 = np.percentile(got, [25, 50, 75]) if len(got) else (np.nan,) * 3
    return LeadSummary(
        n=len(leads),
        missed=len(leads) - len(got),
        median=float(med),
        q1=float(q1),
        q3=float(q3),
        ahead=float((got > 0).mean()) if len(got) else float("nan"),
        approach=float(np.median(approaches)) if len(approaches) else float("nan"),
    )
