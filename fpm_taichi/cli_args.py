"""Argument types and the runtime options shared by every ``fpm-taichi`` command."""

import argparse

from .runtime import ARCHES, PRECISIONS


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


def size_list(text):
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated particle counts such as 10000,20000; got {text!r}")
    if not sizes or min(sizes) < 100:
        raise argparse.ArgumentTypeError(f"every size must be >= 100 particles; got {text!r}")
    return sizes


def number_list(text):
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers; got {text!r}")
    if not values or min(values) <= 0:
        raise argparse.ArgumentTypeError(f"expected positive numbers; got {text!r}")
    return values


def runtime_options(parser, precision_default="f64", precision_help=None):
    group = parser.add_argument_group("runtime")
    group.add_argument("--arch", choices=ARCHES, default="cpu",
                       help="backend (default cpu; auto falls back to the CPU)")
    group.add_argument("--precision", choices=PRECISIONS, default=precision_default,
                       help=precision_help or "floating-point precision (default f64)")
    group.add_argument("--threads", type=positive_int, default=None,
                       help="CPU threads (default: all cores)")
