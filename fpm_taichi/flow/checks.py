"""Validation of user parameters: one message format for every scene, shape and phase."""

import math

import numpy as np


def checked_number(owner, name, value, *, low=None, low_open=False, high=None):
    """Check that ``value`` is a finite real number in the given range."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                         np.floating)) \
            or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be a finite number; got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        rel = ">" if low_open else ">="
        raise ValueError(f"{owner}.{name} must be {rel} {low}; got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{owner}.{name} must be <= {high}; got {value!r}")
    return float(value)
