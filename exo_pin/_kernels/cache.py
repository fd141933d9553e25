"""Where numba caches the compiled kernels (``cache=True``), chosen before the first kernel
module is imported (:mod:`exo_pin._kernels` calls :func:`configure_cache`).

In order: ``NUMBA_CACHE_DIR`` when the user set it; numba's own choice, the ``__pycache__``
folder next to the kernels' sources, when it is writable (an editable or user install);
else (a read-only install, e.g. a system site-packages) ``exo_pin/numba`` in the user's cache
folder (``$XDG_CACHE_HOME``, default ``~/.cache``); else a temporary folder for this process,
with a warning: the kernels then compile on every run (about 30 s), but nothing fails.

numba checks a cached kernel against its own source file only; the kernels call each other
across modules (the compiled loop calls nearly all of them), so the cache files are deleted
whenever any kernel source changed (:func:`drop_stale`: a digest of the sources next to them).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
import tempfile
import warnings
from pathlib import Path

__all__ = ["cache_directory", "cache_folder", "configure_cache", "drop_stale", "index_file", "sources_digest"]


def _writable(folder: Path) -> bool:
    """Whether files can be created in ``folder`` (made if missing)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".exo_pin-probe-"):
            pass
    except OSError:
        return False
    return True


def cache_directory(source_cache: Path, user_cache: Path, writable=_writable) -> tuple[Path | None, str]:
    """(the folder to set as numba's cache directory, or None for numba's own in-tree choice;
    ``"source"``, ``"user"`` or ``"temporary"``). ``writable(folder) -> bool`` tests a folder."""
    if writable(source_cache):
        return None, "source"
    if writable(user_cache):
        return user_cache, "user"
    return Path(tempfile.mkdtemp(prefix="exo_pin-numba-")), "temporary"


def _numba_subfolder(cache_dir: Path, sources: Path) -> Path:
    """Where numba puts the cache files of ``sources``' modules under a user cache directory
    (numba's ``_CacheLocator.get_suitable_cache_subpath``: the folder's name and the SHA-1 of
    its absolute path)."""
    path = os.path.dirname(os.path.abspath(sources / "__init__.py"))
    return cache_dir / "_".join([os.path.split(path)[-1], hashlib.sha1(path.encode()).hexdigest()])


def sources_digest(sources: Path) -> str:
    """SHA-256 of the kernels' sources (every ``*.py`` of ``sources``, by name and content)."""
    h = hashlib.sha256()
    for path in sorted(sources.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def drop_stale(folder: Path, digest: str) -> bool:
    """Delete numba's cache files (``*.nbi``, ``*.nbc``) in ``folder`` when they were made from
    other kernel sources than ``digest`` (recorded in ``folder/exo_pin-kernels.sha256``):
    numba checks a cached kernel against its own source file only, so a kernel that calls one
    from another module (the compiled loop calls them all) would keep the old code after that
    module changed. Returns whether files were deleted."""
    stamp = folder / "exo_pin-kernels.sha256"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    dropped = False
    try:
        for path in [*folder.glob("*.nbi"), *folder.glob("*.nbc")]:
            path.unlink(missing_ok=True)
            dropped = True
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass  # a read-only cache folder: numba then compiles in memory
    return dropped


def configure_cache() -> str:
    """Point numba's cache where it can write (see the module docstring); returns which
    folder was chosen (``"environment"``, ``"source"``, ``"user"`` or ``"temporary"``)."""
    import numba

    if os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR:
        _drop_stale_here(numba)
        return "environment"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    source = Path(__file__).resolve().parent / "__pycache__"
    folder, kind = cache_directory(source, base / "exo_pin" / "numba", writable=_writable)
    if folder is not None:
        numba.config.CACHE_DIR = str(folder)
    _drop_stale_here(numba)
    if kind == "temporary":
        warnings.warn(
            f"exo_pin: no writable folder for numba's cache (the install and {base} are read-only); "
            f"the kernels compile on every run (cache in {folder} for this process only)",
            RuntimeWarning,
            stacklevel=2,
        )
    return kind


def cache_folder() -> Path:
    """The folder numba caches this package's kernels in, as this process chose it
    (:func:`configure_cache`)."""
    import numba

    sources = Path(__file__).resolve().parent
    chosen = numba.config.CACHE_DIR or os.environ.get("NUMBA_CACHE_DIR")
    return _numba_subfolder(Path(chosen), sources) if chosen else sources / "__pycache__"


def index_file(py_func) -> Path:
    """numba's cache index of the kernel whose Python function is ``py_func`` (one of this
    package's, ``cache=True``): it exists once a signature of the kernel is cached. numba's
    naming: ``<module file>.<qualname>-<first line>.py<major><minor><abiflags>.nbi``."""
    stem = Path(inspect.getfile(py_func)).stem
    line = py_func.__code__.co_firstlineno
    version = f"{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"
    return cache_folder() / f"{stem}.{py_func.__qualname__}-{line}.py{version}.nbi"


def _drop_stale_here(numba) -> None:
    """:func:`drop_stale` on the folder numba caches this package's kernels in."""
    drop_stale(cache_folder(), sources_digest(Path(__file__).resolve().parent))
