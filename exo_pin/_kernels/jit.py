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
"""

from __future__ import annotations

import types as _pytypes
from collections.abc import Callable
from typing import Any

from numba import njit
from numba.core.registry import CPUDispatcher

__all__ = ["KernelDispatcher", "entry", "kernel"]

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


def kernel(func: Callable | None = None, **options: Any):
    """Compile ``func`` (used bare or with numba options) as a kernel only other kernels call:
    cached, without the GIL, without wrappers (:class:`KernelDispatcher`)."""

    def wrap(f: Callable) -> KernelDispatcher:
        dispatcher = KernelDispatcher(
            py_func=f, locals={}, targetoptions={"nopython": True, **_DEFAULTS, **options, **_NO_WRAPPERS}
        )
        dispatcher.enable_caching()
        return dispatcher

    return wrap if func is None else wrap(func)


def entry(func: Callable | None = None, **options: Any):
    """Compile ``func`` as a kernel Python calls (and kernels may): an ordinary cached
    ``njit`` function without the GIL."""
    decorate = njit(cache=True, **{**_DEFAULTS, **options})
    return decorate if func is None else decorate(func)
