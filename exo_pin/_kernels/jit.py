"""How the kernels are compiled: :func:`entry` for a kernel Python calls, :func:`kernel` for one
that only other kernels call.

numba gives every compiled function a CPython wrapper (unboxing each argument from Python
objects) and a C wrapper (for first-class function calls), whether or not Python ever calls
it; for the compiled loop's call tree that is about a sixth of the cold compile (the wrappers
of functions with thirty array arguments are large). :func:`kernel` compiles without both. A
kernel made that way cannot be entered from Python through numba (it has no entry point), so
:class:`KernelDispatcher` sends a call from Python (a test, a notebook) to a twin: the same
Python function compiled on its first such call as an ordinary cached ``njit`` function under
the name ``<name>__py`` (its own cache files: numba's cache index does not record the
wrappers, so the two must not share one). Both compile the same source with the same options:
the twin's results are the kernel's, bit for bit.

Every kernel is cached on disk (``cache=True``, see :mod:`~exo_pin._kernels.cache`) and
releases the GIL (``nogil=True``).

Reference counting (``refcounts``). numba's runtime counts references to every array it
manages: each view (``x[a:b]``, ``K[stage]``) and each array taken out of a tuple is counted
up on creation and down when it dies, two calls with an atomic operation each. In the
compiled loop's plant step and tick that was 15-18 % of a step (benchmarks/README.md). A
kernel that allocates no array needs none of it: the arrays it sees are its arguments' (kept
alive by its caller) and views of them. ``refcounts=False`` compiles a kernel without it
(numba's ``_nrt=False``), and numba passes the setting down: its callees compile without it
too, except those marked ``refcounts=True``. Every kernel that allocates an array or returns
one (a view included) must be so marked: numba hands a returned array to its caller as a
new reference, which a caller that counts references releases; returned by a kernel
compiled without counting it was never taken, and the array would be freed under its
owner. (A kernel without the mark is compiled once per signature, in whichever setting its
first caller has, so it must be right in both: it takes arrays and returns numbers.)
tests/test_kernels.py and tests/test_compiled_loop.py check the marks and that the loop
frees every array it allocates. ``None`` (the default) takes the caller's setting, or
numba's (counted) from Python. The arithmetic is the same either way: results are bit for
bit the same.
"""

from __future__ import annotations

import types as _pytypes
from collections.abc import Callable
from typing import Any

from numba import njit
from numba.core.registry import CPUDispatcher

__all__ = ["KernelDispatcher", "entry", "kernel", "refcount_setting"]

_DEFAULTS = {"nogil": True}
_NO_WRAPPERS = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}


class KernelDispatcher(CPUDispatcher):
    """A numba dispatcher compiled without its CPython and C wrappers (see the module
    docstring). Kernels call it as any compiled function; a call from Python goes to
    :attr:`twin`, the same function compiled with its wrappers on that first call."""

    _twin: CPUDispatcher | None = None

    @property
    def twin(self) -> CPUDispatcher:
        """The Python-callable compilation of this kernel's function (made on first use)."""
        if self._twin is None:
            f = self.py_func
            g = _pytypes.FunctionType(
                f.__code__, f.__globals__, f.__name__ + "__py", f.__defaults__, f.__closure__
            )
            g.__qualname__ = f.__qualname__ + "__py"
            g.__module__ = f.__module__
            g.__doc__ = f.__doc__
            options = {
                k: v for k, v in self.targetoptions.items() if k not in _NO_WRAPPERS and k != "nopython"
            }
            self._twin = njit(cache=True, **options)(g)
        return self._twin

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.twin(*args, **kwargs)


def _refcount_option(refcounts: bool | None) -> dict:
    return {} if refcounts is None else {"_nrt": bool(refcounts)}


def kernel(func: Callable | None = None, *, refcounts: bool | None = None, **options: Any):
    """Compile ``func`` (used bare or with numba options) as a kernel only other kernels call:
    cached, without the GIL, without wrappers (:class:`KernelDispatcher`). ``refcounts``: see
    the module docstring (True for a kernel that allocates, False for one whose call tree
    should not count references, None to take the caller's)."""

    def wrap(f: Callable) -> KernelDispatcher:
        targetoptions = {
            "nopython": True,
            **_DEFAULTS,
            **options,
            **_refcount_option(refcounts),
            **_NO_WRAPPERS,
        }
        dispatcher = KernelDispatcher(py_func=f, locals={}, targetoptions=targetoptions)
        dispatcher.enable_caching()
        return dispatcher

    return wrap if func is None else wrap(func)


def entry(func: Callable | None = None, *, refcounts: bool | None = None, **options: Any):
    """Compile ``func`` as a kernel Python calls (and kernels may): an ordinary cached
    ``njit`` function without the GIL. ``refcounts`` as for :func:`kernel`."""
    decorate = njit(cache=True, **{**_DEFAULTS, **options, **_refcount_option(refcounts)})
    return decorate if func is None else decorate(func)


def refcount_setting(dispatcher: Any) -> bool | None:
    """A kernel's ``refcounts`` setting (True, False, or None: the caller's)."""
    value = dispatcher.targetoptions.get("_nrt")
    return None if value is None else bool(value)
