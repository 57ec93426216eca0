"""What the package accepts from its users, each rule in one place: counts given as arguments
(K, T, episodes, steps), and whether a file may be unpickled. The core, the configs, the
teachers and the command line all use it.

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
import os
from typing import Any

# Set to "1" (by --trust-pickle) to let a teacher file be unpickled; an environment variable, so
# that it reaches the runs a sweep starts in other processes.
TRUST_PICKLE_VARIABLE = "SNAPSHOTRL_TRUST_PICKLE"


def trust_pickle(given: bool | None = None) -> bool:
    """Whether the user opted in to unpickling files: ``given``, or else the environment."""
    return os.environ.get(TRUST_PICKLE_VARIABLE, "") == "1" if given is None else bool(given)


def count_rule(minimum: int) -> str:
    """What a count of at least ``minimum`` must be, in words."""
    return "a positive integer" if minimum == 1 else f"an integer >= {minimum}"


def check_count(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int if it is an integer of at least ``minimum`` (bools are not), else a
    one-line ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be {count_rule(minimum)}, got {value!r}")
    return int(value)
