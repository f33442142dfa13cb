"""Campaigns: a stand-off x P_inf x resolution matrix of sphmpi runs, one netCDF cube.

- :mod:`.spec`: the campaign file, its validation and expansion into cases
  (stable ids, readable names, the no-wall reference cases);
- :mod:`.results`: when a case's output is complete and valid;
- :mod:`.runner`: runs the cases as ``mpiexec -n N sphmpi run`` processes,
  resumable, one runner per directory;
- :mod:`.cube`: aggregation into ``cube.nc`` (xarray);
- :mod:`.cli`: the ``sphmpi campaign run|aggregate`` command
  (:func:`add_campaign_parser`, :func:`cmd_campaign`; ``python -m
  sphmpi.campaign`` runs it stand-alone via :func:`main`).

``workflows/Snakefile`` runs the same cases through Snakemake.
"""

from typing import Any

from .cli import add_campaign_parser, cmd_campaign, main
from .results import CaseCheck, check_case
from .spec import AXES, NO_WALL, Campaign, CampaignError, Case, load_campaign, parse_campaign

__all__ = [
    "AXES",
    "NO_WALL",
    "Campaign",
    "CampaignError",
    "Case",
    "CaseCheck",
    "add_campaign_parser",
    "aggregate",
    "build_cube",
    "characteristic_pressure",
    "check_case",
    "cmd_campaign",
    "load_campaign",
    "main",
    "parse_campaign",
]

_CUBE_NAMES = ("aggregate", "build_cube", "characteristic_pressure")


def __getattr__(name: str) -> Any:
    # the cube needs xarray (~1 s of import): loaded on first use, so that
    # ``sphmpi run`` reaches its first step sooner
    if name in _CUBE_NAMES:
        from . import cube

        return getattr(cube, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
