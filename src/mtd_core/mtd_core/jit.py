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

numba is imported at the first call of any kernel, not with the modules
that define them: importing it costs about 0.5 s of CPU, and most of a
run's processes (the evaluator, the launcher, a random or stationary agent,
a command that refuses its arguments) never call one. At that first call
every kernel defined so far becomes its numba dispatcher, in place in each
module that holds it, so that a kernel compiled later finds its callees as
numba objects, as it would with an eager `numba.njit`. Work done once at
start-up in every process (a scenario's random layout) runs a kernel's own
Python code instead (`interpreted`), so it needs no numba.
"""

import functools
import sys
import threading
import types

_PENDING = []
'''Every kernel and intrinsic defined before numba was loaded, in definition order.'''
_loaded = False
_LOADING = threading.RLock()
'''Held while numba loads and while a kernel is defined: two threads' first kernel calls load it once.'''


class _Deferred:
    """A kernel (or an intrinsic) until numba is loaded; afterwards it only forwards to what it became."""

    def __init__(self, function, make):
        functools.update_wrapper(self, function)
        self.make = make
        self.compiled = None
        _PENDING.append(self)

    def __call__(self, *args, **kwargs):
        if self.compiled is None:
            _load_numba()
        return self.compiled(*args, **kwargs)

    def __repr__(self):
        return f'<kernel {self.__module__}.{self.__qualname__}>'


class _Intrinsic(_Deferred):
    """An LLVM intrinsic: it has no Python code to interpret."""


def _load_numba():
    """Import numba, make every pending kernel, and put each in place of its stand-in in the modules holding it."""
    global _loaded
    with _LOADING:
        if _loaded:
            return
        import numba
        import numba.extending
        for deferred in _PENDING:
            deferred.compiled = deferred.make(numba)
            if isinstance(deferred, _Intrinsic):
                _INTRINSICS.append(deferred.compiled)
        holders = {deferred.__module__ for deferred in _PENDING}
        for name, module in list(sys.modules.items()):
            if module is None or not (name in holders or name == 'mtd_core' or name.startswith('mtd_core.')):
                continue
            namespace = vars(module)
            for key, value in list(namespace.items()):
                if isinstance(value, _Deferred):
                    namespace[key] = value.compiled
        _PENDING.clear()
        _loaded = True


def load():
    """Import numba, make every kernel and start numba's code generator now: for a node whose first kernel
    call would be inside a timed step. The generator's start is most of a first call's cost (about 0.2 s of CPU
    idle, several times that on a loaded host); each kernel's own first call then only loads it from the cache."""
    _load_numba()
    _identity(0.0)


def njit(function):
    """`function` compiled, cached on disk, callable without the GIL."""
    def make(numba):
        return numba.njit(cache=True, nogil=True, error_model='numpy')(function)
    with _LOADING:
        if _loaded:
            import numba
            return make(numba)
        return _Deferred(function, make)


@njit
def _identity(x):
    return x


def fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma), for kernels that must equal numpy code that fuses.

    `np.dot` of two 2-vectors is OpenBLAS's ddot, which OpenBLAS picks by CPU:
    on the Intel hosts the kernels were made on it computes `0.0 + fma(a1, b1,
    fma(a0, b0, 0.0))`, on AMD EPYC (Zen) `a0 b0 + a1 b1`. `geometry_kernels.dot`
    writes the first out, so the kernels give the same numbers on every host.
    """
    import numba
    sig = numba.types.float64(numba.types.float64, numba.types.float64, numba.types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return sig, codegen


fma = _Intrinsic(fma, lambda numba, typing=fma: numba.extending.intrinsic(typing))
_INTRINSICS = [fma]

_INTERPRETED = {}


def interpreted(kernel):
    """The kernel's own Python code, whose callees are interpreted too: the kernel's numbers without numba.

    For work done once in every process, such as placing a scenario's random
    obstacles, where importing numba would cost more than the loop.
    """
    function = getattr(kernel, 'py_func', None) or kernel.__wrapped__
    twin = _INTERPRETED.get(function)
    if twin is None:
        namespace = dict(function.__globals__)
        twin = types.FunctionType(function.__code__, namespace, function.__name__, function.__defaults__,
                                  function.__closure__)
        _INTERPRETED[function] = twin       # before its callees: a kernel that calls itself finds its twin
        try:
            for name in function.__code__.co_names:
                value = namespace.get(name)
                if any(value is intrinsic for intrinsic in _INTRINSICS):
                    raise TypeError(f'{kernel!r} calls the intrinsic {name}, which has no Python code')
                if isinstance(value, _Deferred) or (callable(value) and hasattr(value, 'py_func')):
                    namespace[name] = interpreted(value)
        except TypeError:
            del _INTERPRETED[function]
            raise
    return twin
