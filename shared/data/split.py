"""The fixed train/test split of §3.3: 7 training and 3 test trials per group.

A group is (object, target pressure, procedure). The permutation of each group's repetitions is
drawn from the dataset seed and the group's name, so the split is fixed for a seed and does not
depend on the order trials were collected in.
"""

from __future__ import annotations

import zlib

import numpy as np

from slipguard.constants import TEST_TRIALS, TRAIN_TRIALS


def held_out_repetitions(seed: int, group: str, n_reps: int) -> set[int]:
    """Which repetition indices of a group are test trials (3 of 10, scaled for other sizes)."""
    n_test = round(n_reps * TEST_TRIALS / (TRAIN_TRIALS + TEST_TRIALS))
    rng = np.random.default_rng([seed, zlib.crc32(group.encode())])
    return {int(i) for i in rng.permutation(n_reps)[:n_test]}
