"""Command-line flags from a config dataclass; each field's docstring is its help text."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import textwrap
from typing import Any, Sequence


def field_docs(config_type: type) -> dict[str, str]:
    """The string literal under each field of a dataclass (and its bases), read from the source."""
    docs: dict[str, str] = {}
    for cls in reversed(config_type.__mro__):  # a subclass's docstring wins
        if not dataclasses.is_dataclass(cls):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
        for node, following in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)):  # fmt: skip
                docs[node.target.id] = str(following.value.value).strip()
    return docs


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def add_config_arguments(parser: argparse.ArgumentParser, config_type: type, skip: Sequence[str] = ()) -> None:
    docs = field_docs(config_type)
    for f in dataclasses.fields(config_type):
        if f.name in skip:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        flag = "--" + f.name.replace("_", "-")
        help_text = f"{docs.get(f.name, '')} (default: {default!r})"
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_text)
        elif isinstance(default, dict):
            parser.add_argument(flag, type=json.loads, default=default, help=help_text + "; JSON")
        elif isinstance(default, int):
            kind = positive_int if default > 0 and f.name not in ("seed", "threads") else int
            parser.add_argument(flag, type=kind, default=default, help=help_text)
        else:
            parser.add_argument(flag, type=type(default), default=default, help=help_text)


def config_from_args(config_type: type, args: argparse.Namespace) -> Any:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(config_type) if hasattr(args, f.name)}
    return config_type(**values)


def parse_config(config_type: type, argv: Sequence[str] | None, description: str | None) -> tuple[Any, bool]:
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(parser, config_type)
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    args = parser.parse_args(argv)
    return config_from_args(config_type, args), args.resume
