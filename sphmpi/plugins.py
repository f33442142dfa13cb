"""Sub-command families made of drop-in modules: ``sphmpi chart KIND``, ``sphmpi study KIND``.

Each module of a family package (``sphmpi/charts/``, ``sphmpi/study/``) that
defines the four names below becomes one sub-command; nothing else needs
registering::

    NAME = "pareto"                      # the sub-command
    HELP = "error against cost, log-log" # one line for --help

    def add_arguments(parser: argparse.ArgumentParser) -> None: ...
    def run(args: argparse.Namespace, log: logging.Logger) -> int: ...   # exit code

Modules import heavy libraries (matplotlib, xarray) inside ``run`` so that
``sphmpi --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
from types import ModuleType
from typing import Any

__all__ = ["add_family_parser", "family_modules"]


def family_modules(package: str) -> dict[str, ModuleType]:
    """NAME -> module for every sub-command module of ``package`` (sorted by NAME)."""
    pkg = importlib.import_module(package)
    found: dict[str, ModuleType] = {}
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{package}.{info.name}")
        if all(hasattr(mod, a) for a in ("NAME", "HELP", "add_arguments", "run")):
            found[mod.NAME] = mod
    return dict(sorted(found.items()))


def add_family_parser(subparsers: Any, command: str, package: str, help_text: str,
                      parser_class: type[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``sphmpi COMMAND KIND ...`` with one sub-command per module of ``package``.

    The chosen module is stored as ``args.family_module``; call its ``run``.
    """
    fam = subparsers.add_parser(command, help=help_text, description=help_text)
    sub = fam.add_subparsers(dest=f"{command}_kind", required=True, parser_class=parser_class)
    for name, mod in family_modules(package).items():
        sp = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(sp)
        sp.set_defaults(family_module=mod)
    return fam
