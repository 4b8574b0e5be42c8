"""Command lines from dataclasses: a flag per field, the field's docstring as its help.

The training scripts declare their arguments as a dataclass with a docstring under each
field (CleanRL style) and parse them with :func:`parse_dataclass`::

    >>> import dataclasses
    >>> @dataclasses.dataclass
    ... class Args:
    ...     total_timesteps: int = 1000
    ...     \"\"\"environment steps\"\"\"
    ...     progress: bool = True
    ...     \"\"\"show a progress bar\"\"\"
    >>> parse_dataclass(Args, ["--total-timesteps", "50", "--no-progress"])
    Args(total_timesteps=50, progress=False)
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import shlex
import sys
import textwrap
from pathlib import Path

__all__ = ["field_docs", "parse_dataclass", "record_command"]


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass (field name → text); empty when
    the class's source is not available (e.g. defined interactively)."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    tree = ast.parse(textwrap.dedent(source))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            docs[node.target.id] = nxt.value.value
    return docs


def parse_dataclass(cls, argv=None, description: str = ""):
    """Parse ``argv`` into an instance of the dataclass ``cls`` (``--field-name`` flags;
    booleans get ``--flag/--no-flag``; ``int``, ``float`` and ``str`` fields are typed)."""
    from .cli import OneLineParser  # errors as one line "prog: error: ..." (exit 2)

    docs = field_docs(cls)
    parser = OneLineParser(description=description)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        ftype = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if ftype == "bool":
            parser.add_argument(
                flag,
                action=argparse.BooleanOptionalAction,
                default=f.default,
                help=docs.get(f.name, ""),
            )
            continue
        kind = {"int": int, "float": float}.get(ftype.replace(" | None", ""), str)
        parser.add_argument(flag, type=kind, default=f.default, help=docs.get(f.name, ""))
    return cls(**vars(parser.parse_args(argv)))


def record_command(out_dir, argv=None) -> str:
    """Append the command line that started this run to ``out_dir/COMMAND.txt`` (``argv``
    is what the script parsed; ``None`` means ``sys.argv[1:]``) and return it."""
    args = sys.argv[1:] if argv is None else list(argv)
    command = "python " + shlex.join([sys.argv[0], *args])
    with (Path(out_dir) / "COMMAND.txt").open("a") as f:
        f.write(command + "\n")
    return command
