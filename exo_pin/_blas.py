"""Limit BLAS threads on import.

exo_pin's matrices are at most about 15 x 15: a multi-threaded BLAS makes them several times
slower (thread wake-ups dominate; measured 7x on reduced_model). On import, exo_pin limits
the BLAS to EXO_PIN_BLAS_THREADS threads (default 1; "0" leaves the BLAS untouched).
Parallel work belongs in processes (``exo-pin sweep``).
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits


def limit_blas_threads() -> None:
    """Apply the EXO_PIN_BLAS_THREADS limit (default 1) to every loaded BLAS."""
    n = int(os.environ.get("EXO_PIN_BLAS_THREADS", "1"))
    if n > 0:
        threadpool_limits(limits=n, user_api="blas")


limit_blas_threads()
