"""Block-form discrete linear filters: one frame of samples per call, state kept between calls.

A stateful linear filter run over a block of N samples is linear in (state, inputs), so one
block is two small matrix products (the lifted state-space form). This replaces a Python loop
per sample, and it gives the same numbers as `scipy.signal.lfilter` with carried state (checked
in the tests). Systems are (A, B, C, D) tuples; helpers build them from lfilter (b, a)
coefficients and connect them (independent channels; branches summed into a shared filter).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

System = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # A, B, C, D


def from_ba(b: np.ndarray, a: np.ndarray) -> System:
    """SISO state space of the lfilter-convention filter b(z^-1) / a(z^-1)."""
    b = np.atleast_1d(np.asarray(b, dtype=float))
    a = np.atleast_1d(np.asarray(a, dtype=float))
    if a.size == 0 or a[0] == 0.0:
        raise ValueError("from_ba: leading denominator coefficient must be non-zero")
    n = max(b.size, a.size)
    b = np.pad(b, (0, n - b.size)) / a[0]  # equal-length z^-1 polynomials
    a = np.pad(a, (0, n - a.size)) / a[0]
    if n == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[b[0]]])
    am, bm, cm, dm = signal.tf2ss(b, a)
    return am, bm, cm.reshape(1, -1), dm.reshape(1, 1)


def gain(k: float = 1.0) -> System:
    """A stateless gain (a branch that passes its input straight through)."""
    return from_ba([k], [1.0])


def parallel(*systems: System) -> System:
    """Independent channels side by side: input j drives system j, output j is its output."""
    return (
        _block_diag([s[0] for s in systems]),
        _block_diag([s[1] for s in systems]),
        _block_diag([s[2] for s in systems]),
        _block_diag([s[3] for s in systems]),
    )


def sum_into(post: System, branches: list[System]) -> System:
    """One input per SISO branch; the branch outputs are summed and filtered by `post`."""
    a1, b1, c1, d1 = parallel(*branches)
    a3, b3, c3, d3 = post
    ones = np.ones((1, len(branches)))
    c_sum, d_sum = ones @ c1, ones @ d1  # the summed branch output
    n1, n3 = a1.shape[0], a3.shape[0]
    a = np.block([[a1, np.zeros((n1, n3))], [b3 @ c_sum, a3]])
    b = np.vstack([b1, b3 @ d_sum])
    c = np.hstack([d3 @ c_sum, c3])
    return a, b, c, d3 @ d_sum


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    """Block-diagonal stack that also accepts zero-sized blocks."""
    rows = sum(m.shape[0] for m in mats)
    cols = sum(m.shape[1] for m in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r, c = r + m.shape[0], c + m.shape[1]
    return out


class Lifted:
    """A MIMO system run N samples at a time: inputs (m, N) -> outputs (p, N), state (n,).

    Signals are channel-major (one row per input or output) so that callers fill rows.
    """

    def __init__(self, system: System, block: int) -> None:
        a, b, c, d = (np.asarray(x, dtype=float) for x in system)
        self.n, self.m, self.p, self.block = a.shape[0], b.shape[1], c.shape[0], block
        powers = [np.eye(self.n)]
        for _ in range(block):
            powers.append(a @ powers[-1])
        markov = [d] + [c @ powers[k] @ b for k in range(block - 1)]  # impulse response
        toep = np.zeros((self.p, block, self.m, block))  # [out, time, in, time]
        obs = np.zeros((self.p, block, self.n))
        ctrl = np.zeros((self.n, self.m, block))
        for k in range(block):
            obs[:, k, :] = c @ powers[k]
            ctrl[:, :, k] = powers[block - 1 - k] @ b
            for j in range(k + 1):
                toep[:, k, :, j] = markov[k - j]
        self._toep = toep.reshape(self.p * block, self.m * block)  # block lower triangular
        self._obs = obs.reshape(self.p * block, self.n)
        self._an = powers[block]  # (n, n)
        self._ctrl = ctrl.reshape(self.n, self.m * block)

    def zero_state(self) -> np.ndarray:
        """The state at rest."""
        return np.zeros(self.n)

    def run(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter one block: u (m, N) (or (N,) for one input), state x -> ((p, N), next x)."""
        flat = u.reshape(-1)
        y = self._toep @ flat + self._obs @ x
        return y.reshape(self.p, self.block), self._an @ x + self._ctrl @ flat
