"""Weight rows in transparent huge pages, where Linux offers them: the forward streams them every step.

A CPU forward of a big net is a stream through its weights: 16 MB per
individual per step for `atari-large`, far more than the caches keep between
two steps, so every step walks the page tables of the whole stream again. In
4 KiB pages that is a page-table entry every 4 KiB (~4,000 per individual),
evicted by the emulator step in between; in 2 MiB pages, eight. Measured on
the 2-core development Xeon (docs/performance-forward.md): the forward of 2
individuals 8-9% faster, the forward-and-emulator loop 4-5%.

`zeros` asks for them with ``madvise(MADV_HUGEPAGE)`` on an anonymous
mapping aligned to 2 MiB (the kernel's ``transparent_hugepage`` setting
``madvise``, a common default, gives huge pages only where asked; ``always``
gives them anyway, ``never`` not at all). Where the platform has no such
advice (not Linux), or the array is smaller than one huge page, it is
``np.zeros``. Only where the bytes lie changes, never a value: the forward's
bits are the same (tests/test_policies.py).
"""

from __future__ import annotations

import mmap

import numpy as np

HUGE_PAGE = 2 << 20  # bytes: x86-64's and arm64's (4 KiB granule) transparent huge page


def zeros(shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
    """A zeroed, writable, C-contiguous array of `shape`, in huge pages where the system gives them."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    advice = getattr(mmap, "MADV_HUGEPAGE", None)
    flags = getattr(mmap, "MAP_PRIVATE", 0) | getattr(mmap, "MAP_ANONYMOUS", 0)
    if advice is None or not flags or nbytes < HUGE_PAGE:
        return np.zeros(shape, dtype=dtype)
    region = mmap.mmap(-1, nbytes + HUGE_PAGE, flags=flags)  # anonymous memory is zero; one page of slack to align
    try:
        region.madvise(advice)
    except OSError:  # a kernel without transparent huge pages: ordinary pages, the same array
        pass
    raw = np.frombuffer(region, dtype=np.uint8)  # the array keeps the mapping alive
    start = -raw.ctypes.data % HUGE_PAGE
    return raw[start : start + nbytes].view(dtype).reshape(shape)
