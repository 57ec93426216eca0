"""snapshotrl: students that start their episodes from exact snapshots of a teacher's states.

The core (this package's top level) needs only numpy, gymnasium and mujoco (no torch):

>>> import snapshotrl
>>> sorted(n for n in snapshotrl.__all__ if n[0].islower())
['capture', 'collect', 'fingerprint', 'make_vector_env', 'method_settings', 'register_stateless_wrapper', 'restore', 'verify']
"""

__version__ = "0.1.0"

from .dataset import SnapshotDataset, collect  # noqa: E402 (needs __version__)
from .errors import DatasetFileError, SnapshotError, SnapshotMismatchError, UnsupportedEnvError
from .replay import ReplayReport, verify
from .snapshot import (
    EnvFingerprint,
    Snapshot,
    SupportsSnapshot,
    capture,
    fingerprint,
    register_stateless_wrapper,
    restore,
)
from .wrappers import (  # noqa: E402
    ABLATION,
    METHODS,
    EpisodeStart,
    JumpStart,
    SnapshotReset,
    make_vector_env,
    method_settings,
)

__all__ = [
    "ABLATION",
    "METHODS",
    "DatasetFileError",
    "EnvFingerprint",
    "EpisodeStart",
    "JumpStart",
    "ReplayReport",
    "Snapshot",
    "SnapshotDataset",
    "SnapshotReset",
    "SnapshotError",
    "SnapshotMismatchError",
    "SupportsSnapshot",
    "UnsupportedEnvError",
    "__version__",
    "capture",
    "collect",
    "fingerprint",
    "make_vector_env",
    "method_settings",
    "register_stateless_wrapper",
    "restore",
    "verify",
]
