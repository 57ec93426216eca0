"""The one rule for counts given as arguments (K, T, episodes, steps): what they take, how a
wrong one is refused. The core, the configs and the command line all use it.

>>> check_count("truncate", 100, 1)
100
>>> check_count("clusters", 0, 1)
Traceback (most recent call last):
ValueError: clusters must be a positive integer, got 0
>>> check_count("phase_steps", -1, 0)
Traceback (most recent call last):
ValueError: phase_steps must be an integer >= 0, got -1
"""

from __future__ import annotations

import numbers
from typing import Any


def count_rule(minimum: int) -> str:
    """What a count of at least ``minimum`` must be, in words."""
    return "a positive integer" if minimum == 1 else f"an integer >= {minimum}"


def check_count(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int if it is an integer of at least ``minimum`` (bools are not), else a
    one-line ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be {count_rule(minimum)}, got {value!r}")
    return int(value)
