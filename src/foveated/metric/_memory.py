"""Returning freed heap memory to the operating system between the metric's stages (glibc only).

CPU tensors below glibc's mmap threshold (which grows to 32 MB once a large block is freed)
live on the malloc heap; the metric's many mid-sized temporaries of a 4K image leave it
fragmented, so the process keeps hundreds of MB it no longer uses, and each further call
grows it. ``malloc_trim(0)`` hands the free pages back. Elsewhere (macOS, Windows, musl)
this is a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import lru_cache

__all__ = ["release_freed_memory"]


@lru_cache(maxsize=1)
def _malloc_trim():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError, TypeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def release_freed_memory() -> None:
    """Give free malloc-heap pages back to the system (``malloc_trim(0)``) where glibc provides it."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)
