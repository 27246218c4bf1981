"""Optional parts of the install (pyproject's extras): a command that needs one says so in a line.

The serving services (sensor, predictor, controller, the ROS 2 bridge and a real arm) need only
the core install; the simulated rig needs `sim` (pybullet, which has no wheels for Python 3.12+
or macOS arm64), training and evaluation `train` (scikit-learn, skl2onnx), the real Penn
recordings and plots `data` (h5py, matplotlib), the live Foxglove view `view` (foxglove-sdk).
"""

from __future__ import annotations

import importlib.util

from slipguard.errors import UserError

EXTRAS = {
    "sim": ("pybullet",),
    "train": ("sklearn", "skl2onnx"),
    "data": ("h5py", "matplotlib"),
    "view": ("foxglove",),
}


class MissingExtraError(UserError):
    """A command whose optional dependencies are not installed."""


def need(module: str, extra: str, what: str) -> None:
    """Raise one line naming the extra to install when `module` is not importable."""
    if importlib.util.find_spec(module) is None:
        raise MissingExtraError(
            f"{what} needs {module}, which is not installed: pip install 'slipguard[{extra}]'"
        )


def need_extra(extra: str, what: str) -> None:
    """Every module of `extra` (EXTRAS) importable, or one line naming it."""
    for module in EXTRAS[extra]:
        need(module, extra, what)
