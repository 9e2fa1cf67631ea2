"""Silencing what native libraries print straight to the process's stdout or stderr."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_fd(fd: int) -> Iterator[None]:
    """Send C-level writes to file descriptor ``fd`` (1 stdout, 2 stderr) to /dev/null for the block.

    Python exceptions raised inside still propagate (and print after the block)."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
