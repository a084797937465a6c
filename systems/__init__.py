"""Relief's systems: plain functions over the World, each with its numba kernels."""
