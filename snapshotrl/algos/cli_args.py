"""Command-line flags from a config dataclass; each field's docstring is its help text."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import textwrap
from collections.abc import Sequence
from typing import Any

from ..checks import count_rule
from .config import minimum_of


def field_docs(config_type: type) -> dict[str, str]:
    """The string literal under each field of a dataclass (and its bases), read from the source."""
    docs: dict[str, str] = {}
    for cls in reversed(config_type.__mro__):  # a subclass's docstring wins
        if not dataclasses.is_dataclass(cls):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
        for node, following in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
            ):
                docs[node.target.id] = str(following.value.value).strip()
    return docs


def int_at_least(minimum: int):
    """An argparse type: an integer of at least ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {count_rule(minimum)}, got {value}")
        return value

    parse.__name__ = "integer"  # what argparse names in its errors
    return parse


def add_config_arguments(
    parser: argparse.ArgumentParser,
    config_type: type,
    skip: Sequence[str] = (),
    flags: dict[str, Sequence[str]] | None = None,
    only_given: bool = False,
    defaults: dict[str, Any] | None = None,
) -> None:
    """One flag per field of ``config_type`` (``--learning-starts`` for ``learning_starts``), its
    type, range and choices from the field's metadata (algos/config.py), its help the field's
    docstring. ``flags`` renames some (``{"env_id": ["--env", "--env-id"]}``); with
    ``only_given``, flags left out of the command line are left out of the namespace, so that
    the config class's own defaults apply; ``defaults`` replaces some defaults (in the help,
    and as values given)."""
    docs = field_docs(config_type)
    for f in dataclasses.fields(config_type):
        if f.name in skip:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        replaced = f.name in (defaults or {})
        default = defaults[f.name] if replaced else default
        names = (flags or {}).get(f.name) or ["--" + f.name.replace("_", "-")]
        given = {"dest": f.name, "help": f"{docs.get(f.name, '')} (default: {default!r})"}
        given["default"] = argparse.SUPPRESS if only_given and not replaced else default
        if isinstance(default, bool):
            parser.add_argument(*names, action=argparse.BooleanOptionalAction, **given)
        elif isinstance(default, dict):
            parser.add_argument(
                *names, type=json.loads, **{**given, "help": given["help"] + "; JSON"}
            )
        elif isinstance(default, int):
            parser.add_argument(*names, type=int_at_least(minimum_of(f)), **given)
        elif f.metadata.get("choices"):
            parser.add_argument(*names, choices=f.metadata["choices"], **given)
        else:
            parser.add_argument(*names, type=type(default), **given)


def parse_assignments(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items (``--set``): VALUE is JSON, or else a plain string.

    >>> parse_assignments(["learning_rate=1e-3", "clusters=[3, 6]", "teacher=runs/weak/model.pt"])
    {'learning_rate': 0.001, 'clusters': [3, 6], 'teacher': 'runs/weak/model.pt'}
    """
    settings: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set takes KEY=VALUE, got {item!r}")
        try:
            settings[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            settings[key.strip()] = value  # a plain string
    return settings


def config_from_args(config_type: type, args: argparse.Namespace) -> Any:
    values = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(config_type)
        if hasattr(args, f.name)
    }
    return config_type(**values)


def parse_config(
    config_type: type, argv: Sequence[str] | None, description: str | None
) -> tuple[Any, bool]:
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_config_arguments(parser, config_type)
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its checkpoint"
    )
    args = parser.parse_args(argv)
    return config_from_args(config_type, args), args.resume
