"""The teachers shipped with the package: which envs and algorithms have one, which one
``builtin`` means, their files and cards (no torch).

A shipped teacher is ``builtin_teachers/<env>-<algorithm>.pt`` with its card (``.json``) beside
it. The teacher source ``builtin:<algorithm>`` names one; plain ``builtin`` means the teacher of
the student's own algorithm where one is shipped for the env, else the first shipped of
:data:`PREFERRED` (TD3's, as the paper's teachers for every algorithm were its best).

>>> builtin_source("Hopper-v4", "td3")
'builtin:td3'
>>> parse_builtin("builtin:ppo"), parse_builtin("builtin"), parse_builtin("runs/model.pt")
('ppo', '', None)
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

BUILTIN = "builtin"
PREFERRED = ("td3", "sac", "ppo")  # what plain ``builtin`` falls back to, in this order
# Runs recorded before teachers were shipped for several algorithms wrote plain "builtin":
# the only shipped teachers then were TD3's.
LEGACY_BUILTIN = "builtin:td3"


def _folder() -> Path:
    return Path(str(resources.files("snapshotrl") / "builtin_teachers"))


def shipped() -> dict[tuple[str, str], Path]:
    """(env id, algorithm) -> model file, for every teacher in the package."""
    found = {}
    for path in sorted(_folder().glob("*.pt")):
        env_id, _, algorithm = path.stem.rpartition("-")
        if env_id and algorithm in PREFERRED:
            found[(env_id, algorithm)] = path
    return found


BUILTIN_ENVS = tuple(sorted({env for env, _ in shipped()}))  # the envs with a shipped teacher


def builtin_teachers(algorithm: str | None = None) -> dict[str, Path]:
    """Env id -> shipped model file: ``algorithm``'s teachers, or (None) the teacher plain
    ``builtin`` falls back to on each env (the first shipped of :data:`PREFERRED`)."""
    found: dict[str, Path] = {}
    for (env_id, algo), path in sorted(shipped().items(), key=lambda i: PREFERRED.index(i[0][1])):
        if algorithm in (None, algo):
            found.setdefault(env_id, path)
    return dict(sorted(found.items()))


def parse_builtin(source: object) -> str | None:
    """The algorithm a ``builtin`` source names: ``"ppo"`` for ``builtin:ppo``, ``""`` for plain
    ``builtin`` (the student's), None for a source that is not a built-in teacher."""
    text = str(source)
    if text == BUILTIN:
        return ""
    if text.startswith(BUILTIN + ":"):
        return text.split(":", 1)[1]
    return None


def builtin_source(env_id: str, algorithm: str | None = None, source: str = BUILTIN) -> str:
    """``builtin:<algorithm>``: the shipped teacher that ``source`` (``builtin`` or
    ``builtin:<algorithm>``) means for a student of ``algorithm`` on ``env_id``.

    Raises:
        ValueError: no such teacher is shipped (the message lists the ones that are).
    """
    asked = parse_builtin(source)
    if asked is None or (not asked and source != BUILTIN):
        raise ValueError(
            f"{source!r} is not a built-in teacher: builtin, or builtin:<algorithm> with one of "
            + ", ".join(PREFERRED)
        )
    have = sorted(algo for env, algo in shipped() if env == env_id)
    if asked:
        if asked not in PREFERRED:
            raise ValueError(
                f"unknown teacher {source!r}: builtin:<algorithm> takes one of {', '.join(PREFERRED)}"
            )
        if asked not in have:
            raise ValueError(
                f"no built-in {asked} teacher for {env_id}; "
                + (f"built-in for {env_id}: {', '.join(have)}" if have else _listing(asked))
            )
        return f"{BUILTIN}:{asked}"
    for algo in ((algorithm,) if algorithm else ()) + PREFERRED:
        if algo in have:
            return f"{BUILTIN}:{algo}"
    raise ValueError(f"no built-in teacher for {env_id}; {_listing()}")


def _listing(algorithm: str | None = None) -> str:
    envs = sorted({env for env, algo in shipped() if algorithm in (None, algo)})
    return f"built-in{' ' + algorithm if algorithm else ''}: {', '.join(envs) or 'none'}"


def resolve(source: str | None, env_id: str, algorithm: str | None) -> str | None:
    """The teacher a run of ``algorithm`` on ``env_id`` learns from when asked for ``source``:
    a built-in one by its full name (:func:`builtin_source`), any other source as given."""
    if source is None or parse_builtin(source) is None:
        return source
    return builtin_source(env_id, algorithm, source)


def recorded_teacher(sources: dict[str, Any]) -> str | None:
    """The teacher a run's ``sources.json`` says it learned from: a built-in one by its full
    name (``builtin:td3``; older runs, which wrote plain ``builtin``, had TD3's:
    :data:`LEGACY_BUILTIN`), any other as it was asked for."""
    requested = sources.get("requested_teacher", sources.get("teacher"))
    if parse_builtin(requested) is None:
        return requested
    resolved = sources.get("teacher")
    return resolved if parse_builtin(resolved) else LEGACY_BUILTIN


def builtin_model(env_id: str, algorithm: str | None = None, source: str = BUILTIN) -> Path:
    """The model file of :func:`builtin_source`'s teacher."""
    return shipped()[(env_id, builtin_source(env_id, algorithm, source).split(":", 1)[1])]


def builtin_card(env_id: str, algorithm: str | None = None) -> dict[str, Any] | None:
    """The card (JSON next to the model: its score, steps, history) of the built-in teacher
    that plain ``builtin`` means for a student of ``algorithm`` (None: the first shipped of
    :data:`PREFERRED`) on ``env_id``; None if the env has none."""
    try:
        model = builtin_model(env_id, algorithm)
    except ValueError:
        return None
    card = model.with_suffix(".json")
    return json.loads(card.read_text()) if card.exists() else None
