"""A swapped model's first load in a child process with a hard time limit: whatever the model
does (a crash in onnxruntime, a self-test that never ends), the serving process only waits for
a verdict off its loop, and the child is killed at VALIDATE_LIMIT_S.

`python -m slipguard.predictor.validate SOURCE [CHECK_SET MIN_F1]` reads a ModelSwap from stdin,
builds the SlipModel (guard, session, self-test), scores it on the check set when one is given
(check_set.py) and exits 0, or prints `<ErrorClass>: <message>` and exits 1.
"""

from __future__ import annotations

import ctypes
import signal
import subprocess
import sys
from pathlib import Path

from slipguard.messages import ModelSwap, decode, encode
from slipguard.predictor import models
from slipguard.predictor.check_set import CheckSet

VALIDATE_LIMIT_S = 120.0  # the child's import, load and self-test (a busy machine: tens of s)
_ERRORS = {cls.__name__: cls for cls in (models.ModelError, models.ModelCardError,
                                         models.ModelIntegrityError, models.ModelFormatError,
                                         models.ModelInputError, models.RegistryError,
                                         models.ModelQualityError)}  # fmt: skip


def _die_with_parent() -> None:
    """Child pre-exec (Linux): SIGKILL when the predictor dies, so no validation outlives it."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def validate_in_child(
    swap: ModelSwap, source: str, check: CheckSet | None = None, limit_s: float = VALIDATE_LIMIT_S
) -> None:
    """Load `swap` once in a child process (and score it on `check`); the child's one-line error
    re-raised here (its class when it is a model error), or ModelFormatError when it crashed or
    ran past `limit_s`."""
    argv = [sys.executable, "-m", "slipguard.predictor.validate", source]
    if check is not None:
        argv += [str(check.root), repr(check.min_f1)]
    try:
        done = subprocess.run(argv,
                              input=encode(swap), capture_output=True, timeout=limit_s,
                              preexec_fn=_die_with_parent)  # fmt: skip
    except subprocess.TimeoutExpired:
        raise models.ModelFormatError(
            f"{source}: loading the model did not finish in {limit_s:g} s (killed)"
        ) from None
    if done.returncode == 0:
        return
    line = (done.stderr.decode(errors="replace").strip().splitlines() or [""])[-1]
    name, _, message = line.partition(": ")
    if name in _ERRORS and message:
        raise _ERRORS[name](message)
    raise models.ModelFormatError(
        f"{source}: the model's validation process failed (exit code {done.returncode}): "
        f"{line[:200] or 'no output'}"
    )


def main() -> int:
    """The child: one ModelSwap on stdin, a verdict as the exit code."""
    from slipguard.predictor.runtime import SlipModel

    source = sys.argv[1] if len(sys.argv) > 1 else "swap"
    try:
        swap = decode(ModelSwap, sys.stdin.buffer.read())
        model = SlipModel(models.decode_card(swap.card, source), swap.onnx, source)
        if len(sys.argv) > 3:
            CheckSet(Path(sys.argv[2]), float(sys.argv[3])).check(model)
    except Exception as err:
        print(f"{type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
