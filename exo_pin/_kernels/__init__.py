"""Compiled numeric kernels for the hot path (numba, cached on disk after the first call).

Each kernel has a plain-numpy reference elsewhere in the package, and a test holds the two
together (to 1e-12 relative).
"""
