"""Where numba caches the compiled kernels (``cache=True``), chosen before the first kernel
module is imported (:mod:`exo_pin._kernels` calls :func:`configure_cache`).

In order: ``NUMBA_CACHE_DIR`` when the user set it; numba's own choice, the ``__pycache__``
folder next to the kernels' sources, when it is writable (an editable or user install);
else (a read-only install, e.g. a system site-packages) ``exo_pin/numba`` in the user's cache
folder (``$XDG_CACHE_HOME``, default ``~/.cache``); else a temporary folder for this process,
with a warning: the kernels then compile on every run (about 30 s), but nothing fails.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

__all__ = ["cache_directory", "configure_cache"]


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


def configure_cache() -> str:
    """Point numba's cache where it can write (see the module docstring); returns which
    folder was chosen (``"environment"``, ``"source"``, ``"user"`` or ``"temporary"``)."""
    import numba

    if os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR:
        return "environment"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    source = Path(__file__).resolve().parent / "__pycache__"
    folder, kind = cache_directory(source, base / "exo_pin" / "numba", writable=_writable)
    if folder is not None:
        numba.config.CACHE_DIR = str(folder)
    if kind == "temporary":
        warnings.warn(
            f"exo_pin: no writable folder for numba's cache (the install and {base} are read-only); "
            f"the kernels compile on every run (cache in {folder} for this process only)",
            RuntimeWarning,
            stacklevel=2,
        )
    return kind
