"""pybullet, imported without its `pybullet build time: ...` line in the user's output.

pybullet's module init prints its build date (to stdout, or stderr in a spawned worker);
every simulating process would print it. The import runs with fds 1 and 2 pointed at
/dev/null, C stdio flushed before they are put back (the buffered line cannot leak out later);
an import error is still raised as Python's own.
"""

from __future__ import annotations

import ctypes
import os
import sys


def _quiet_import():
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    try:
        with open(os.devnull, "w") as null:
            for fd in saved:
                os.dup2(null.fileno(), fd)
            try:
                import pybullet
            finally:
                ctypes.CDLL(None).fflush(None)  # the C library's buffers, to /dev/null
                for fd, copy in saved.items():
                    os.dup2(copy, fd)
    finally:
        for copy in saved.values():
            os.close(copy)
    return pybullet


p = _quiet_import()
