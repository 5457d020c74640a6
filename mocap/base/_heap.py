"""Give the freed heap back to the operating system between the stages of a long fusion or pipeline.

The optical stage's and the estimates' temporaries (hundreds of MB on an hour of capture) are
freed, but glibc's allocator keeps most of them mapped for reuse: the resident memory stays at the
stage's peak and the filter's history is then added on top of it. ``malloc_trim(0)`` hands the free
pages back (it changes no value, only what the process holds). Elsewhere (not glibc) a no-op.
"""
from __future__ import annotations

import ctypes
import sys

_LIBC = None


def _libc():
    """glibc (loaded once), or None off Linux or where it is not found."""
    global _LIBC
    if _LIBC is None and sys.platform.startswith("linux"):
        try:
            _LIBC = ctypes.CDLL("libc.so.6")
        except OSError:
            return None
    return _LIBC


def release_freed_memory() -> bool:
    """Return the allocator's free pages to the OS (glibc ``malloc_trim``); True if it did."""
    try:
        return bool(_libc().malloc_trim(0))
    except AttributeError:                  # no glibc (None) or no malloc_trim
        return False


def large_arrays_mapped(threshold: int = 1 << 20) -> bool:
    """Let glibc give every allocation of ``threshold`` bytes or more its own mapping (returned to
    the OS when freed) instead of raising its mmap threshold to the largest array freed so far,
    after which arrays of up to 32 MB stay in a heap that fragments; True if set. Measured on a
    62-min fuse: the same CPU time, ~50 MB less peak memory."""
    try:
        return bool(_libc().mallopt(-3, int(threshold)))      # M_MMAP_THRESHOLD
    except AttributeError:                  # no glibc (None) or no mallopt
        return False
