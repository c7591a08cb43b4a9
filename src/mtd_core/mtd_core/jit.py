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
import numba.extending


def njit(function):
    """`function` compiled, cached on disk, callable without the GIL."""
    return numba.njit(cache=True, nogil=True, error_model='numpy')(function)


@numba.extending.intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma), for kernels that must equal numpy code that fuses.

    `np.dot` of two 2-vectors is OpenBLAS's ddot, which on x86 hosts with
    FMA computes `0.0 + fma(a1, b1, fma(a0, b0, 0.0))`; `geometry_kernels.dot`
    writes that out so the kernels give its numbers on every host.
    """
    sig = numba.types.float64(numba.types.float64, numba.types.float64, numba.types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return sig, codegen
