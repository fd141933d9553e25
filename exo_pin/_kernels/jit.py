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

Optimized once, in the caller. numba links the LLVM code of every kernel a function calls into
that function's own module and optimizes the whole module again (that is how it inlines across
functions), so a kernel's code is optimized once in its own module and once more in every
caller up the tree: C2's tick three times on the way to the compiled loop, in C2's tick, in the
cascade's tick and in the loop, and made machine code as often. A :func:`kernel`'s own
machine code never runs (Python calls its twin; kernels link its code), so its module skips
numba's module-level passes and its machine code (:class:`_KernelLibrary`): its functions get
numba's function-level passes as every function does, and the module passes and the code
generator run where the code runs, in the entry (:func:`entry`) at the top of the tree, over
the whole tree at once. This cut a cold first run's compile by about a quarter
(benchmarks/README.md). The optimizer only reorders what IEEE arithmetic allows (numba sets no
fast-math flags): ``exo-pin reproduce`` gave every number bit for bit as before, and
tests/test_compiled_loop.py holds the loop to the reference path.
"""

from __future__ import annotations

import types as _pytypes
from collections.abc import Callable
from typing import Any

from llvmlite import binding as llvm
from numba import njit
from numba.core.codegen import JITCodeLibrary, RuntimeLinker
from numba.core.compiler import Compiler
from numba.core.registry import CPUDispatcher

__all__ = ["KernelDispatcher", "entry", "kernel", "refcount_setting"]

_DEFAULTS = {"nogil": True}
_NO_WRAPPERS = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}
_ENV_PREFIX = "_ZN08NumbaEnv"  # numba's environment globals (numba.core.base.get_env_name)


class _KernelLibrary(JITCodeLibrary):
    """numba's code library of a :func:`kernel`: its module is linked into its callers' modules,
    which optimize it and make its machine code (see the module docstring), so it skips both.

    What numba needs of a library's own machine code is its environment globals: numba writes
    the address of each function's environment into a global ``_ZN08NumbaEnv...`` of the
    library's machine code when it compiles or loads it. A kernel's library hands numba's code
    generator (and its cache, as object code) a module of those globals alone; its functions
    stay in the module that callers link (and that the cache keeps as bitcode, as numba always
    does). A module numba must resolve symbols in at run time (recursion) is made whole."""

    def _optimize_final_module(self) -> None:
        return None

    def _finalize_final_module(self) -> None:
        full = self._final_module
        if any(gv.name.startswith(RuntimeLinker.PREFIX) for gv in full.global_variables):
            super()._finalize_final_module()
            return
        self._finalize_dynamic_globals()  # numba's checks, on the whole module
        self._verify_declare_only_symbols()
        envs = "\n".join(str(gv) for gv in full.global_variables if gv.name.startswith(_ENV_PREFIX))
        head = f'target triple = "{full.triple}"\ntarget datalayout = "{full.data_layout}"'
        stub = llvm.parse_assembly(f"{head}\n{envs}\n")
        stub.name = full.name + ".environments"
        self._environment_module = stub
        self._final_module = stub  # numba's finalisation hands this module to its engine
        try:
            super()._finalize_final_module()
        finally:
            self._final_module = full  # what callers link and the cache keeps as bitcode


class _KernelCompiler(Compiler):
    """numba's compiler with the compiled function's code library a :class:`_KernelLibrary`."""

    def compile_extra(self, func: Callable) -> Any:
        if self.state.library is None:
            library = self.state.targetctx.codegen().create_library(func.__qualname__)
            library.enable_object_caching()  # as numba's lowering does: the cache serializes it
            library.__class__ = _KernelLibrary
            self.state.library = library
        return super().compile_extra(func)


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
        dispatcher = KernelDispatcher(
            py_func=f, locals={}, targetoptions=targetoptions, pipeline_class=_KernelCompiler
        )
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
