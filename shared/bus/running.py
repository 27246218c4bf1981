"""Where a running `slipguard up` listens, so the tools find it without `--connect`.

`up` picks free ports; once its stack is ready it writes `<run dir>/<prefix>.json` naming the
endpoint and its own pid, and removes it when it stops. A tool given no `--connect` reads the
file of its prefix (a file left by a killed launcher, whose pid is gone, is ignored) and
otherwise dials zenoh's well-known router port. The run dir is $SLIPGUARD_RUN_DIR, else
$XDG_RUNTIME_DIR/slipguard, else /tmp/slipguard-<uid>.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def run_dir() -> Path:
    """The directory of the running stacks' files (created by `record_stack`)."""
    if env := os.environ.get("SLIPGUARD_RUN_DIR"):
        return Path(env)
    if xdg := os.environ.get("XDG_RUNTIME_DIR"):
        return Path(xdg) / "slipguard"
    return Path(tempfile.gettempdir()) / f"slipguard-{os.getuid()}"


def _file(prefix: str) -> Path:
    return run_dir() / (prefix.replace("/", "+") + ".json")


def record_stack(prefix: str, endpoint: str) -> Path:
    """Say that this process runs the stack of `prefix`, reachable at `endpoint`."""
    path = _file(prefix)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"endpoint": endpoint, "pid": os.getpid(), "prefix": prefix}))
    tmp.replace(path)  # a reader never sees half a file
    return path


def forget_stack(prefix: str) -> None:
    """Remove the file of `prefix` if this process wrote it (a newer launcher's stays)."""
    path = _file(prefix)
    try:
        if json.loads(path.read_text()).get("pid") == os.getpid():
            path.unlink()
    except (OSError, ValueError):
        pass


def running_stack(prefix: str) -> str | None:
    """The endpoint of the live `slipguard up` serving `prefix`, or None."""
    try:
        entry = json.loads(_file(prefix).read_text())
        pid, endpoint = int(entry["pid"]), str(entry["endpoint"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return endpoint if Path(f"/proc/{pid}").exists() else None
