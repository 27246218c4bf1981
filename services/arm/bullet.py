"""pybullet, imported without its `pybullet build time: ...` line in the user's output.

pybullet's module init printf()s its build date to stdout; every simulating process would
print it. The import runs with fd 1 pointed at /dev/null (C stdio flushed before it is put
back, so the buffered line cannot leak out later).
"""

from __future__ import annotations

import ctypes
import os
import sys


def _quiet_import():
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            try:
                import pybullet
            finally:
                ctypes.CDLL(None).fflush(None)  # the C library's buffered stdout, to /dev/null
                os.dup2(saved, 1)
    finally:
        os.close(saved)
    return pybullet


p = _quiet_import()
