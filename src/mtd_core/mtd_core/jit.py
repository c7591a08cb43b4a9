"""The compiled kernels' decorator: numba's `njit`, the one place mtd_core imports numba.

A step of the science is many small numpy calls on arrays of a few dozen
rows (docs/benchmarks.md), so their cost is the calls, not the arithmetic.
The kernels that replace them are compiled once and cached on disk
(`cache=True`, beside the module, or numba's user cache where the source is
not writable), so a sensor process loads them instead of compiling at
start-up. No `fastmath`: each kernel does the IEEE operations of the numpy
code it replaces, in an order stated where it differs (a sum over a loop
instead of numpy's pairwise sum or a matrix product).
`error_model='numpy'` gives numpy's inf and nan on a division by zero.
"""

import numba


def njit(function):
    """`function` compiled, cached on disk, callable without the GIL."""
    return numba.njit(cache=True, nogil=True, error_model='numpy')(function)
