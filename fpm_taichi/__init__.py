"""fpm-taichi: the finite pointset method for two-phase flow, on Taichi."""
__version__ = "0.1.0"
