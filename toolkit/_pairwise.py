"""numpy's summation order, written out for the compiled kernels that must give numpy's bits.

numpy adds the values of a reduction along a contiguous axis by ``pairwise_sum`` (numpy's
``loops_utils.h``); a compiled kernel that stands for a numpy ``sum`` or ``mean`` over rows calls
:func:`pairwise_sum` (wrapped by numba in the kernel's module, e.g.
:mod:`hiercorr.consistency_compiled`) so that its numbers are numpy's to the last bit (issue 13,
seventh part).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["PAIRWISE_BLOCK", "pairwise_sum"]


PAIRWISE_BLOCK = 128
"""numpy's ``PW_BLOCKSIZE``: rows of at most this many values are summed by eight running sums;
the compiled kernels take rows up to this length (their callers use numpy for longer ones)."""


def pairwise_sum(a: NDArray[np.float64], lo: int, n: int) -> float:
    """``a[lo:lo + n].sum()`` in numpy's order for ``n <=`` :data:`PAIRWISE_BLOCK` (numpy's
    ``pairwise_sum`` of an add reduction along a contiguous axis): below 8 values one running sum
    from 0; else eight running sums over the values in strides of 8, combined as ``((r0 + r1) +
    (r2 + r3)) + ((r4 + r5) + (r6 + r7))``, then the rest added one by one. (Longer rows, which
    numpy splits in halves, go to numpy: a recursive kernel crashes when numba loads it from its
    cache.) Plain Python: a compiled module wraps it with numba beside its own kernels."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res
