"""Argument types and the runtime options shared by every ``fpm-taichi`` command."""

import argparse

from ..engine.runtime import ARCHES, PRECISIONS


def positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _comma_list(text, convert, valid, what):
    """Comma-separated values through ``convert``, each passing ``valid``; ``what``
    describes them in the error."""
    try:
        values = [convert(part) for part in text.split(",") if part.strip()]
    except ValueError:
        values = []
    if not values or not all(valid(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected {what}; got {text!r}")
    return values


def size_list(text):
    return _comma_list(text, int, lambda v: v >= 100,
                       "comma-separated particle counts such as 10000,20000, every size "
                       "must be >= 100 particles")


def number_list(text):
    return _comma_list(text, float, lambda v: v > 0, "comma-separated positive numbers")


def divisions_list(text):
    return _comma_list(text, int, lambda v: v >= 8,
                       "comma-separated whole numbers of particles per wavelength (or "
                       "per unit length), at least 8")


def runtime_options(parser, precision_default="f64", precision_help=None):
    group = parser.add_argument_group("runtime")
    group.add_argument("--arch", choices=ARCHES, default="cpu",
                       help="backend (default cpu; auto falls back to the CPU)")
    group.add_argument("--precision", choices=PRECISIONS, default=precision_default,
                       help=precision_help or "floating-point precision (default f64)")
    group.add_argument("--threads", type=positive_int, default=None,
                       help="CPU threads (default: all cores)")
