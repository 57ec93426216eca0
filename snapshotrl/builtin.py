"""The teachers shipped with the package: which envs have one, their files and cards (no torch)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

BUILTIN_ENVS = ("Hopper-v4", "Walker2d-v4", "HalfCheetah-v4")


def builtin_teachers() -> dict[str, Path]:
    """Env id -> shipped model file."""
    folder = resources.files("snapshotrl") / "builtin_teachers"
    found = {}
    for env_id in BUILTIN_ENVS:
        path = Path(str(folder / f"{env_id}-td3.pt"))
        if path.exists():
            found[env_id] = path
    return found


def builtin_card(env_id: str) -> dict[str, Any] | None:
    """The card (JSON next to the model: its score, steps, history) of ``env_id``'s built-in
    teacher, or None if it has none."""
    model = builtin_teachers().get(env_id)
    if model is None or not model.with_suffix(".json").exists():
        return None
    return json.loads(model.with_suffix(".json").read_text())
