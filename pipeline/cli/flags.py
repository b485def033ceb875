"""Command-line flags generated from a config dataclass, and its dotted `--set`.

A command lists the fields it offers as flags (`Flag("env.n_per_team", "--scale")`); each
flag's type, choices, default and help come from the field: its annotation, its declared
choices, the default config's value and its docstring. A switch is `--x` for a field off by
default and `--no-x` for one on by default. Every flag defaults to "not given", so that a
command applies only what the user typed (`changes`), in order, after its own defaults.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import typing
from dataclasses import dataclass
from typing import Any, Callable

from pipeline.core.fields import config_class, field_types, split_set

_DEST = "config:"


@dataclass(frozen=True)
class Flag:
    """A flag that sets the config field at the dotted `path`."""

    path: str
    name: str | None = None
    """Default: the field's name, `--no-` before it for a switch on by default."""
    help: str | None = None
    """Default: the first sentence of the field's docstring (a switch's, for `--no-x`, after
    "switch off what is on by default:"); give one that says what `--no-x` does."""
    choices: tuple | None = None
    """Default: the field's declared choices."""
    required: bool = False


_DOCS: dict[type, dict[str, str]] = {}


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of the dataclass `cls` (and of its bases); parsed from
    the source once a process (~10 ms a class, and every flag of every command asks)."""
    if cls not in _DOCS:
        _DOCS[cls] = _parse_field_docs(cls)
    return _DOCS[cls]


def _parse_field_docs(cls: type) -> dict[str, str]:
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__[:-1]):
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0]
        body = tree.body if isinstance(tree, ast.ClassDef) else []
        for node, after in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _field(root: Any, path: str) -> tuple[dataclasses.Field, Any, Any, str]:
    """(field, annotation, default value, docstring) of the dotted `path` in the default config `root`;
    a None level (h-MADDPG's hierarchy of a default TrainConfig) takes its class's defaults."""
    *parents, last = path.split(".")
    node = root
    for part in parents:
        parent, node = node, getattr(node, part)
        if node is None:
            node = typing.cast(type, config_class(field_types(type(parent))[part]))()
    f = next(f for f in dataclasses.fields(node) if f.name == last)
    return f, field_types(type(node))[last], getattr(node, last), field_docs(type(node)).get(last, "")


def flag_name(root: Any, flag: Flag) -> str:
    f, kind, default, _ = _field(root, flag.path)
    if flag.name is not None:
        return flag.name
    name = f.name.replace("_", "-")
    return f"--no-{name}" if kind is bool and default else f"--{name}"


def add_flags(parser: Any, root: Any, flags: tuple[Flag, ...]) -> None:
    """Add `flags` of the default config `root` to an argparse parser (or group)."""
    for flag in flags:
        f, kind, default, doc = _field(root, flag.path)
        name = flag_name(root, flag)
        text = (flag.help or doc.split(". ")[0].rstrip(".")).replace("%", "%%")
        kwargs: dict[str, Any] = {"dest": _DEST + flag.path, "default": None, "required": flag.required}
        if kind is bool:
            kwargs.update(action="store_const", const=not default)
            if default and flag.help is None:  # the docstring says what the flag switches off
                text = f"switch off what is on by default: {text[:1].lower()}{text[1:]}"
        else:
            bounds = f.metadata.get("bounds")
            choices = flag.choices or (bounds.choices if bounds is not None else None)
            kwargs.update(type=int if kind is int else float if kind is float else str)
            if choices:
                kwargs["choices"] = sorted(choices)
            else:
                kwargs["metavar"] = name.lstrip("-").replace("-", "_").upper()
            if not flag.required:
                text += f" (default: {default})"
        parser.add_argument(name, help=text, **kwargs)


def add_set(parser: Any, example: str = "", help: str = "", dest: str = "set") -> None:
    """The repeatable `--set KEY=VALUE` (dotted keys) of every command that takes one."""
    parser.add_argument(
        "--set",
        dest=dest,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=help or f"override any config field by its dotted key, e.g. --set {example} (repeatable)",
    )


def changes(
    args: argparse.Namespace, root: Any, flags: tuple[Flag, ...], alias: Callable[[str], str] = str
) -> tuple[dict, dict]:
    """(dotted key -> value, dotted key -> label for errors) of the flags given, then of
    --set (its keys through `alias`), which wins."""
    values, labels = {}, {}
    for flag in flags:
        value = getattr(args, _DEST + flag.path)
        if value is not None:
            name = flag_name(root, flag)
            values[flag.path], labels[flag.path] = value, name if isinstance(value, bool) else f"{name} {value}"
    for key, text in split_set(args.set).items():
        values[alias(key)], labels[alias(key)] = text, f"--set {key}={text}"
    return values, labels


def given(args: argparse.Namespace, root: Any, flags: tuple[Flag, ...]) -> list[str]:
    """The names of the flags in `flags` the user gave."""
    return [flag_name(root, f) for f in flags if getattr(args, _DEST + f.path) is not None]
