"""Command lines from one declaration: a dataclass whose fields are the arguments.

Each field becomes the flag ``--x-y`` (field ``x_y``; ``metadata["flag"]`` overrides it) with
the field's default, its type (``metadata["type"]``, a parsing function, overrides it) and the
help in ``metadata["help"]``; ``bool`` fields get ``--x / --no-x``. Other metadata keys are
``choices``, ``nargs``, ``metavar``, ``action: "append"`` (a repeatable flag; the field then
receives a tuple, empty when the flag is not given) and ``positional: True`` (an optional
positional argument ``X_Y`` instead of a flag). A bad command line raises
``error`` with argparse's one-line message instead of printing a usage block and exiting.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any


def parse(cls, argv, *, prog: str, description: str, error: type[Exception]):
    """An instance of the dataclass ``cls`` from the command line ``argv``."""
    parser = _Parser(prog=prog, description=description)
    parser.error_class = error
    hints = typing.get_type_hints(cls)
    dests = {}
    for f in dataclasses.fields(cls):
        if "help" not in f.metadata:
            continue  # not a command-line argument
        options = _options(f, hints[f.name])
        if f.metadata.get("positional"):
            options.pop("required", None)
            parser.add_argument(f.name, nargs="?", **options)
        else:
            flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
            parser.add_argument(flag, dest=f.name, **options)
        dests[f.name] = f
    values = vars(parser.parse_args(argv))
    for name, f in dests.items():
        if f.metadata.get("action") == "append":
            values[name] = tuple(values[name] or ())
    return cls(**values)


class _Parser(argparse.ArgumentParser):
    error_class: type[Exception] = ValueError

    def error(self, message):
        raise self.error_class(message)


def _options(f: dataclasses.Field, hint) -> dict[str, Any]:
    meta = f.metadata
    base = next((t for t in typing.get_args(hint) if t is not type(None)), hint)
    kw: dict[str, Any] = {"help": meta["help"]}
    if f.default is dataclasses.MISSING:
        kw["required"] = True
    elif meta.get("action") == "append":
        kw.update(action="append", default=None)
    else:
        kw["default"] = f.default
        if f.default not in (None, "") and "default" not in kw["help"]:
            kw["help"] += f" (default: {f.default})"
    if base is bool:
        kw["action"] = argparse.BooleanOptionalAction
    elif "nargs" in meta:
        kw.update(type=typing.get_args(base)[0], nargs=meta["nargs"])
        kw["metavar"] = f.name.upper().rstrip("S")
    elif meta.get("action") != "append" or "type" in meta:
        kw["type"] = meta.get("type", base)
        kw["metavar"] = f.name.upper()
    for key in ("choices", "metavar"):
        if key in meta:
            kw[key] = meta[key]
    if "choices" in meta and "metavar" not in meta:
        kw.pop("metavar", None)
    return kw
