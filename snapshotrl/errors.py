"""Errors raised by snapshotrl. Each one says what is wrong and what to do about it."""

from __future__ import annotations


class SnapshotError(Exception):
    """Base class of every error snapshotrl raises on purpose."""


class UnsupportedEnvError(SnapshotError, TypeError):
    """The env (or a wrapper in its stack) cannot be snapshotted exactly.

    snapshotrl never falls back to an approximate copy: it raises this instead.
    """


class SnapshotMismatchError(SnapshotError, ValueError):
    """A snapshot was taken in an env that differs from the one it is restored into."""


class DatasetFileError(SnapshotError, ValueError):
    """A dataset file is truncated, corrupted, or not a snapshotrl dataset."""


class MissingDependencyError(ImportError):
    """An optional dependency (an extra such as ``snapshotrl[experiments]``) is not installed."""


class RunStopped(Exception):
    """A run stopped before its end on purpose (Ctrl-C, SIGTERM, ``--until``), with a
    checkpoint at ``step``: ``--resume`` goes on from there as if it had never stopped."""

    EXIT_STATUS = 75  # EX_TEMPFAIL: not done, try again later

    def __init__(self, step: int, reason: str) -> None:
        super().__init__(f"stopped at step {step:,} ({reason})")
        self.step, self.reason = step, reason
