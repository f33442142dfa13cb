"""Grid convergence of the wall load: docs/results_wall_convergence.md from the cube of
campaigns/wall_convergence.toml.

    python workflows/wall_convergence_report.py CUBE [-o docs/results_wall_convergence.md]
                                                [--figure figures/wall_convergence.png]

For every wall case (gamma, P_inf) and every measure (wall impulse, peak wall
force, peak wall pressure, collapse time, largest jet speed) the script takes
each run of three successive resolutions with a value (20 / 40 / 80 everywhere,
and 40 / 80 / 160 where R0/dL = 160 was run) and applies the grid convergence
index procedure of Celik, Ghia, Roache, Freitas, Coleman & Raad (2008, J. Fluids
Eng. 130, 078001) with :func:`sphmpi.campaign.uncertainty.grid_convergence`, the
function behind the cube's ``<q>_gci`` variables (which hold the finest triplet
only). It writes one table per measure, says which measures converge, explains
the GCI of the wall impulse at gamma 1.2, 5 MPa on 40 / 80 / 160 against the
target, checks the trend of the wall load against gamma (peak wall pressure
rising toward the wall for gamma < 1, Albano & Alexiadis 2021, Fig 4b) once the
GCI band is drawn, and lists the cost of every case. Every number comes from the
cube; rerunning the script on a new cube rewrites the page.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(REPO))

from sphmpi.campaign.uncertainty import (CONVERGED, REFERENCE, GridConvergence,  # noqa: E402
                                         grid_convergence)

#: measure -> (display scale, display unit, name in the text), in table order
MEASURES: dict[str, tuple[float, str, str]] = {
    "wall_impulse": (1.0, "Pa s", "wall impulse"),
    "peak_wall_force": (1e-3, "kN/m", "peak wall force"),
    "peak_wall_pressure": (1e-6, "MPa", "peak wall pressure"),
    "collapse_time": (1e6, "us", "collapse time"),
    "max_jet_speed": (1.0, "m/s", "largest jet speed"),
}
#: the GCI the wall impulse should reach on the finest triplet [1]
TARGET_GCI = 0.10
#: the cell with the extra resolution and the measure whose GCI is the target
TARGET_CELL = (1.2, 5e6)
TARGET_MEASURE = "wall_impulse"
#: the formal order of the SPH discretisation, for the "GCI at order 2" comparison
FORMAL_ORDER = 2.0
#: the two measures whose trend against gamma is checked (paper Fig 4b: peak pressure)
TREND_MEASURES = ("peak_wall_pressure", "wall_impulse")
#: ends of the impulse windows t <= (1 + w) t_c, over the collapse time t_c [1]: the
#: impulse of the collapse itself, apart from the run's end (t_end = "auto" stops a
#: resolution-dependent time after the last probe peak)
IMPULSE_WINDOWS = (0.05, 0.1, 0.2)
#: the window of the all-cells table
IMPULSE_WINDOW = 0.1


@dataclass(frozen=True)
class Triplet:
    """The GCI result of one measure on three successive resolutions of one cell."""

    variant: str
    standoff: float
    p_inf: float
    measure: str
    resolutions: tuple[int, int, int]
    values: tuple[float, float, float]
    result: GridConvergence

    @property
    def finest(self) -> float:
        """The value at the finest of the three resolutions [SI]."""
        return self.values[-1]

    @property
    def fine_change(self) -> float:
        """e_a21 = |phi1 - phi2| / |phi1|: the relative change of the finest pair [1]."""
        return abs(self.values[-1] - self.values[-2]) / abs(self.values[-1])


def triplets(cube: xr.Dataset) -> list[Triplet]:
    """Every run of three successive resolutions with a value, per wall cell and measure."""
    out = []
    resolutions = [int(r) for r in cube["resolution"].values]
    for variant in cube["variant"].values:
        for g in cube["standoff"].values:
            for p in cube["p_inf"].values:
                for m in MEASURES:
                    line = cube[m].sel(variant=variant, standoff=g, p_inf=p).values
                    have = [(r, float(v)) for r, v in zip(resolutions, line)
                            if math.isfinite(float(v))]
                    for i in range(len(have) - 2):
                        res = tuple(r for r, _ in have[i:i + 3])
                        vals = tuple(v for _, v in have[i:i + 3])
                        gc = grid_convergence([1.0 / r for r in res], vals)
                        out.append(Triplet(str(variant), float(g), float(p), m, res, vals, gc))
    return out


def _mpa(p: float) -> str:
    return f"{p / 1e6:g} MPa"


def _num(value: float, scale: float) -> str:
    return f"{value * scale:.4g}" if math.isfinite(value) else "NaN"


def _band(t: Triplet, scale: float) -> str:
    """'extrapolated ± GCI' or the flag."""
    if t.result.flag != CONVERGED:
        return f"**{t.result.flag}**"
    return f"{_num(t.result.extrapolated, scale)} ± {100 * t.result.gci:.3g}%"


def measure_table(rows: list[Triplet], measure: str, variant_column: bool) -> list[str]:
    """One markdown table of a measure: a line per (cell, triplet)."""
    scale, unit, _ = MEASURES[measure]
    head = (["variant"] if variant_column else []) + [
        "gamma", "P_inf", "R0/dL", f"values [{unit}]", "order p",
        f"extrapolated ± GCI [{unit}]", f"finest value [{unit}]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in rows:
        if t.measure != measure:
            continue
        order = f"{t.result.order:.3g}" if t.result.flag == CONVERGED else "-"
        cells = ([t.variant] if variant_column else []) + [
            f"{t.standoff:g}", _mpa(t.p_inf), " / ".join(map(str, t.resolutions)),
            " / ".join(_num(v, scale) for v in t.values), order, _band(t, scale),
            _num(t.finest, scale)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def measure_tables(rows: list[Triplet], variant_column: bool, heading: str) -> list[str]:
    """Every measure's table under ``heading`` (a format with one slot for the measure's
    name and unit, e.g. "## {}")."""
    lines = []
    for m, (_scale, unit, name) in MEASURES.items():
        lines += [heading.format(f"{name[0].upper() + name[1:]} [{unit}]"), "",
                  *measure_table(rows, m, variant_column), ""]
    return lines


def measure_verdict(rows: list[Triplet], measure: str) -> str:
    """A plain sentence: does the measure converge, and how tightly."""
    name = MEASURES[measure][2]
    mine = [t for t in rows if t.measure == measure]
    conv = [t for t in mine if t.result.flag == CONVERGED]
    within = [t for t in conv if t.result.gci <= TARGET_GCI]
    flags = sorted({t.result.flag for t in mine if t.result.flag != CONVERGED})
    if not mine:
        return f"- **{name}**: no triplet with three values."
    gcis = [100 * t.result.gci for t in conv]
    span = ("" if not gcis else f" (GCI {gcis[0]:.2g}%)" if len(gcis) == 1
            else f" (GCI {min(gcis):.2g}% to {max(gcis):.2g}%)")
    if len(conv) == len(mine) and len(within) == len(mine):
        verdict = "converges"
    elif len(conv) == len(mine):
        verdict = "converges, but with a GCI above 10% in some cells"
    elif len(conv) * 2 >= len(mine):
        verdict = "converges in most cells, not in all"
    elif conv:
        verdict = "does not converge in most cells"
    else:
        verdict = "does not converge"
    rest = f"; the others are {', '.join(flags)}" if flags else ""
    return (f"- **{name}** {verdict}: {len(conv)} of {len(mine)} triplets converge{span}, "
            f"{len(within)} of them within {100 * TARGET_GCI:g}%{rest}.")


def converging(rows: list[Triplet], measure: str) -> bool:
    """True iff at least half the triplets of ``measure`` converge (the page's summary)."""
    mine = [t for t in rows if t.measure == measure]
    return bool(mine) and 2 * sum(t.result.flag == CONVERGED for t in mine) >= len(mine)


def summary_sentence(rows: list[Triplet]) -> str:
    """Which measures converge in at least half the triplets, and which do not."""
    yes = [MEASURES[m][2] for m in MEASURES if converging(rows, m)]
    no = [MEASURES[m][2] for m in MEASURES if not converging(rows, m)]
    return ("In short: " + (", ".join(yes) if yes else "no measure")
            + (" converge" if len(yes) != 1 else " converges")
            + " in at least half the triplets; " + (", ".join(no) if no else "none")
            + (" do" if len(no) != 1 else " does") + " not.")


def _split_steps(t: Triplet, windows: dict[int, dict[str, float]]) -> tuple[str, list[dict]]:
    """The two steps of a triplet's impulse split by time: before 1.1 t_c, 1.1-1.2 t_c, after.

    From the sampled integrals of :func:`windowed_impulse`; returns the sentence and,
    per step, the three parts [Pa s].
    """
    parts = []
    for lo, hi in ((t.resolutions[0], t.resolutions[1]), (t.resolutions[1], t.resolutions[2])):
        a, b = windows[lo], windows[hi]
        parts.append({"early": b["0.1"] - a["0.1"],
                      "middle": (b["0.2"] - b["0.1"]) - (a["0.2"] - a["0.1"]),
                      "late": (b["total"] - b["0.2"]) - (a["total"] - a["0.2"]),
                      "lo": lo, "hi": hi})
    text = "; ".join(
        f"of the step {d['lo']} -> {d['hi']} ({d['early'] + d['middle'] + d['late']:+.3g} Pa s "
        f"sampled), {d['early']:+.3g} falls before 1.1 t_c, {d['middle']:+.3g} between 1.1 "
        f"and 1.2 t_c and {d['late']:+.3g} after 1.2 t_c" for d in parts)
    ends = " / ".join(f"{windows[r]['end']:.3g}" for r in t.resolutions)
    return (f"Split by time (timeseries.nc): {text}; the runs end at {ends} t_c.", parts)


def _largest_part(d: dict) -> str:
    names = {"early": "load before 1.1 t_c", "middle": "load between 1.1 and 1.2 t_c",
             "late": "load after 1.2 t_c"}
    return names[max(("early", "middle", "late"), key=lambda k: abs(d[k]))]


def finest_triplet_sentence(rows: list[Triplet]) -> str:
    """Every measure's GCI (or flag) on the target cell's finest triplet."""
    g, p = TARGET_CELL
    cell = [t for t in rows if t.standoff == g and t.p_inf == p]
    if not cell:
        return ""
    finest = max(t.resolutions[-1] for t in cell)
    best = [t for t in cell if t.resolutions[-1] == finest]
    res = " / ".join(map(str, best[0].resolutions))
    return (f"On the finest triplet, {res} at gamma {g:g}, {_mpa(p)}: " + ", ".join(
        f"{MEASURES[t.measure][2]} "
        + (f"GCI {100 * t.result.gci:.3g}% (p = {t.result.order:.3g})"
           if t.result.flag == CONVERGED else t.result.flag) for t in best) + ".")


def target_paragraph(rows: list[Triplet],
                     windows: dict[int, dict[str, float]] | None = None) -> list[str]:
    """The wall impulse GCI of the target cell on its finest triplet, and what limits it.

    ``windows``: resolution -> :func:`windowed_impulse` of the target cell's cases,
    to say which part of the impulse history makes each step (None: not said).
    """
    g, p = TARGET_CELL
    scale, unit, name = MEASURES[TARGET_MEASURE]
    cell = [t for t in rows if t.measure == TARGET_MEASURE and t.standoff == g
            and t.p_inf == p]
    if not cell:
        return [f"The {name} at gamma {g:g}, {_mpa(p)} has no triplet with three values."]
    t = max(cell, key=lambda c: c.resolutions[-1])
    if t.resolutions[-1] <= 80:
        head = (f"The R0/dL = 160 case at gamma {g:g}, {_mpa(p)} has no value in the cube, "
                "so the finest triplet there is " + " / ".join(map(str, t.resolutions)) + ". ")
    else:
        head = ""
    v = " / ".join(f"{x * scale:.4g}" for x in t.values)
    res = " / ".join(map(str, t.resolutions))
    d21 = t.values[2] - t.values[1]
    d32 = t.values[1] - t.values[0]
    changes = (f"the values are {v} {unit} on R0/dL = {res}: the coarse step changes it by "
               f"{100 * d32 / t.values[1]:+.3g}% and the fine step by "
               f"{100 * d21 / t.values[2]:+.3g}% (relative to the finer value)")
    if t.result.flag != CONVERGED:
        return [f"{head}**Target: GCI of the {name} at gamma {g:g}, {_mpa(p)} on {res} "
                f"<= {100 * TARGET_GCI:g}%: not met, the triplet is {t.result.flag}**; "
                f"{changes}. "
                + ("The change grows under refinement instead of shrinking"
                   if t.result.flag == "divergent" else
                   "The change reverses its sign under refinement"
                   if t.result.flag == "oscillatory" else "The differences admit no order")
                + ", so there is no order, extrapolation or GCI: what limits it is that "
                  "these resolutions are not in the asymptotic range for this measure, "
                  "not the size of one step."]
    r21 = t.resolutions[2] / t.resolutions[1]
    met = t.result.gci <= TARGET_GCI
    gci_formal = 1.25 * t.fine_change / (r21**FORMAL_ORDER - 1.0)
    out = (f"{head}**Target: GCI of the {name} at gamma {g:g}, {_mpa(p)} on {res} "
           f"<= {100 * TARGET_GCI:g}%: {'met' if met else 'not met'}, GCI = "
           f"{100 * t.result.gci:.3g}%** (apparent order p = {t.result.order:.3g}, "
           f"extrapolated {t.result.extrapolated * scale:.4g} {unit}); {changes}. "
           f"GCI = 1.25 e21 / (r^p - 1) with e21 = {100 * t.fine_change:.3g}% and "
           f"r^p - 1 = {r21**t.result.order - 1.0:.3g}.")
    split = None
    if windows is not None and all(r in windows for r in t.resolutions):
        sentence, split = _split_steps(t, windows)
        out += " " + sentence
    if not met:
        if gci_formal <= TARGET_GCI and t.result.order < FORMAL_ORDER:
            why = (f" What limits it is the low apparent order, not the fine step alone: at "
                   f"the formal order {FORMAL_ORDER:g} the same fine step would give GCI = "
                   f"{100 * gci_formal:.3g}%. The coarse step is "
                   f"{abs(d32) / abs(d21):.3g} times the fine one where order "
                   f"{FORMAL_ORDER:g} needs {r21**FORMAL_ORDER:.3g}.")
        else:
            why = (f" What limits it is the size of the fine step itself: even at order "
                   f"{FORMAL_ORDER:g} the R0/dL {t.resolutions[1]} -> {t.resolutions[2]} "
                   f"change of {100 * t.fine_change:.3g}% gives GCI = {100 * gci_formal:.3g}%.")
        if split is not None:
            coarse, fine = split
            why += (f" The coarse step is mostly {_largest_part(coarse)}, the fine step "
                    f"mostly {_largest_part(fine)}.")
            if _largest_part(coarse) == "load after 1.2 t_c":
                why += (f" That late load is there at R0/dL {coarse['hi']} and not at "
                        f"{coarse['lo']}, whose run ends at "
                        f"{windows[coarse['lo']]['end']:.3g} t_c. It enlarges the coarse "
                        "step, and so raises the apparent order: up to 1.2 t_c the coarse "
                        f"and fine steps are {coarse['early'] + coarse['middle']:+.3g} and "
                        f"{fine['early'] + fine['middle']:+.3g} Pa s, a load that does not "
                        "yet shrink under refinement.")
        out += why
    return [out]


def trend_paragraph(cube: xr.Dataset, rows: list[Triplet]) -> list[str]:
    """Does the wall load rise toward the wall for gamma < 1, with the GCI band drawn?

    The comparison is at the finest resolution every stand-off has (R0/dL = 80),
    with the band phi1 (1 +- GCI) of its triplet (20 / 40 / 80), the same triplet
    for every stand-off so the bands are alike.
    """
    out = []
    # measure -> P_inf -> one of: holds, ordering, unresolved, opposite, not_monotone
    found: dict[str, dict[float, str]] = {}
    standoffs = sorted(float(g) for g in cube["standoff"].values)
    for m in TREND_MEASURES:
        scale, unit, name = MEASURES[m]
        for variant in cube["variant"].values:
            for p in (float(x) for x in cube["p_inf"].values):
                common = [t for t in rows if t.measure == m and t.p_inf == p
                          and t.variant == str(variant)]
                by_g = {}
                for g in standoffs:
                    ts = [t for t in common if t.standoff == g]
                    # the triplet whose finest resolution is the finest one all stand-offs have
                    if ts:
                        by_g[g] = min(ts, key=lambda t: t.resolutions[-1])
                if len(by_g) != len(standoffs):
                    out.append(f"- {name}, {_mpa(p)}: some stand-off has no triplet.")
                    continue
                res = by_g[standoffs[0]].resolutions[-1]
                vals = [by_g[g].finest for g in standoffs]
                rising = all(a > b for a, b in zip(vals, vals[1:]))
                desc = ", ".join(f"gamma {g:g}: {by_g[g].finest * scale:.4g}"
                                 + (f" ± {100 * by_g[g].result.gci:.2g}%"
                                    if by_g[g].result.flag == CONVERGED
                                    else f" ({by_g[g].result.flag})") for g in standoffs)
                pairs = []
                for a, b in zip(standoffs, standoffs[1:]):
                    ta, tb = by_g[a], by_g[b]
                    # the spread over the triplet's three resolutions, for the cells
                    # without a GCI: a step larger than it is robust to the resolution
                    spread = ("resolution ranges apart" if min(ta.values) > max(tb.values)
                              or min(tb.values) > max(ta.values)
                              else "resolution ranges overlap")
                    if ta.result.flag != CONVERGED or tb.result.flag != CONVERGED:
                        pairs.append((a, b, "no band", spread))
                    elif _apart(ta, tb):
                        pairs.append((a, b, "bands apart", spread))
                    else:
                        pairs.append((a, b, "bands overlap", spread))
                falling = all(a < b for a, b in zip(vals, vals[1:]))
                kinds = {k for _, _, k, _ in pairs}
                robust = all(sp.endswith("apart") for _, _, _, sp in pairs)
                found.setdefault(m, {})[p] = (
                    "not_monotone" if not (rising or falling) else "opposite" if falling
                    else "holds" if kinds == {"bands apart"}
                    else "ordering" if "no band" in kinds and robust else "unresolved")
                if not (rising or falling):
                    verdict = "is not monotone in gamma, so the trend does not hold"
                elif falling:
                    verdict = "falls toward the wall: the opposite of the trend"
                elif kinds == {"bands apart"}:
                    verdict = ("rises toward the wall, and the GCI bands keep every step "
                               "apart: the trend holds against the numerical uncertainty")
                elif "no band" in kinds:
                    verdict = ("rises toward the wall in the values, but some of its "
                               "triplets do not converge, so there is no GCI band to hold "
                               "the trend against; "
                               + ("each step between stand-offs is larger than the spread "
                                  "over R0/dL "
                                  + " / ".join(map(str, by_g[standoffs[0]].resolutions))
                                  + ", so the ordering is robust to the resolution, though "
                                    "its size is not quantified"
                                  if robust else "the values at different resolutions "
                                                 "overlap, so the trend is not established"))
                else:
                    verdict = ("rises toward the wall in the values, but within overlapping "
                               "GCI bands: the trend is not resolved")
                pair_text = "; ".join(f"gamma {a:g} vs {b:g}: {k}, {sp}" for a, b, k, sp in pairs)
                desc = desc + "; " + pair_text
                out.append(f"- {name}, {_mpa(p)}, R0/dL = {res} [{unit}]: {desc}. "
                           f"It {verdict}.")
    phrases = {"holds": "holds against the GCI bands",
               "ordering": "holds in the ordering, which every resolution shares, but "
                           "without a GCI band (the triplets do not all converge)",
               "unresolved": "is within the numerical uncertainty",
               "opposite": "is reversed (the load falls toward the wall)",
               "not_monotone": "does not hold (not monotone in gamma)"}
    answer = []
    for m, by_p in found.items():
        parts = ", ".join(f"at {_mpa(p)} it {phrases[c]}" for p, c in by_p.items())
        answer.append(f"for the {MEASURES[m][2]} {parts}")
    if answer:
        out.insert(0, "Answer: the rise of the wall load toward the wall for gamma < 1: "
                      + "; ".join(answer) + ". In detail:")
        out.insert(1, "")
    return out


def _apart(a: Triplet, b: Triplet) -> bool:
    """True iff the GCI bands phi1 (1 +- GCI) of two converged triplets do not overlap."""
    lo_a, hi_a = sorted((a.finest * (1 - a.result.gci), a.finest * (1 + a.result.gci)))
    lo_b, hi_b = sorted((b.finest * (1 - b.result.gci), b.finest * (1 + b.result.gci)))
    return lo_a > hi_b or lo_b > hi_a


def windowed_impulse(case_dir: Path, p_inf: float,
                     windows: tuple[float, ...]) -> dict[str, float] | None:
    """Impulse of the wall probe up to t = (1 + w) t_c, from a case's timeseries.nc.

    Trapezoidal integral of (p - P_inf)^+ over the samples of timeseries.nc
    (every ``output.every`` steps, not every step as summary.json's
    ``wall_impulse``): ``total`` is that integral over the whole run, to compare
    with ``wall_impulse`` for the sampling error. None if the files are absent.
    """
    import json

    try:
        summary = json.loads((case_dir / "summary.json").read_text(encoding="utf-8"))
        with xr.open_dataset(case_dir / "timeseries.nc", engine="netcdf4") as ds:
            t = np.asarray(ds["time"].values, dtype=float)
            excess = np.clip(np.asarray(ds["wall_probe_pressure"].values, dtype=float) - p_inf,
                             0.0, None)
    except (OSError, ValueError, KeyError):
        return None
    t_c = float(summary.get("collapse_time") or math.nan)
    if not (math.isfinite(t_c) and t.size > 1):
        return None
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (excess[1:] + excess[:-1]) * np.diff(t))])
    out = {f"{w:g}": float(np.interp((1.0 + w) * t_c, t, cumulative)) for w in windows}
    out.update(total=float(cumulative[-1]), end=float(t[-1] / t_c),
               wall_impulse=float(summary.get("wall_impulse") or math.nan))
    return out


def cell_windows(cube: xr.Dataset, cases: Path
                 ) -> dict[tuple[str, float, float], dict[int, dict[str, float]]]:
    """(variant, gamma, P_inf) -> resolution -> :func:`windowed_impulse` of each wall case."""
    out: dict[tuple[str, float, float], dict[int, dict[str, float]]] = {}
    for variant in cube["variant"].values:
        for g in (float(x) for x in cube["standoff"].values):
            for p in (float(x) for x in cube["p_inf"].values):
                cell = out.setdefault((str(variant), g, p), {})
                for r in (int(x) for x in cube["resolution"].values):
                    at = dict(variant=variant, standoff=g, p_inf=p, resolution=r)
                    if str(cube["status"].sel(**at).values) == "skipped":
                        continue
                    name = str(cube["case_name"].sel(**at).values)
                    cid = str(cube["case_id"].sel(**at).values)
                    w = windowed_impulse(cases / f"{name}-{cid}", p, IMPULSE_WINDOWS)
                    if w is not None:
                        cell[r] = w
    return out


def impulse_window_section(
        windows: dict[tuple[str, float, float], dict[int, dict[str, float]]],
        cases: Path) -> list[str]:
    """Where the wall impulse accumulates: per wall case, windows after the collapse."""
    if not any(windows.values()):
        return [f"(No case directories with timeseries.nc at `{cases}`: the impulse windows "
                "need them.)"]
    w_all = f"{IMPULSE_WINDOW:g}"
    multi = len({variant for variant, _, _ in windows}) > 1
    lead = "| variant " if multi else ""
    head = [lead + "| gamma | P_inf | R0/dL | t_end / t_c | "
            + " | ".join(f"I(t <= {1 + w:g} t_c)" for w in IMPULSE_WINDOWS)
            + " | I(whole run), sampled | wall_impulse |",
            "|" + "---|" * (6 + multi + len(IMPULSE_WINDOWS))]
    detail, summary_rows = list(head), []
    for (variant, g, p), values in windows.items():
        cell = (f"| {variant} " if multi else "") + f"| {g:g} | {_mpa(p)} "
        for r, w in values.items():
            detail.append(
                f"{cell}| {r} | {w['end']:.3f} | "
                + " | ".join(f"{w[f'{x:g}']:.4g}" for x in IMPULSE_WINDOWS)
                + f" | {w['total']:.4g} | {w['wall_impulse']:.4g} |")
        have = sorted(values)
        for i in range(len(have) - 2):
            res = have[i:i + 3]
            gc = grid_convergence([1.0 / r for r in res], [values[r][w_all] for r in res])
            vals = " / ".join(f"{values[r][w_all]:.4g}" for r in res)
            band = (f"{gc.extrapolated:.4g} ± {100 * gc.gci:.3g}% (p = {gc.order:.3g})"
                    if gc.flag == CONVERGED else f"**{gc.flag}**")
            whole = grid_convergence([1.0 / r for r in res],
                                     [values[r]["wall_impulse"] for r in res])
            whole_band = (f"{100 * whole.gci:.3g}%" if whole.flag == CONVERGED
                          else whole.flag)
            summary_rows.append(f"{cell}| {' / '.join(map(str, res))} | "
                                f"{vals} | {band} | {whole_band} |")
    return [
        "The run ends (`time.t_end = \"auto\"`) once the probe's excess pressure has "
        "stayed below `time.decay_fraction` of its last peak for `time.auto_margin` t_c, so "
        "the time over which "
        "`wall_impulse` integrates depends on the resolution: a late rebound peak at one "
        "resolution prolongs that run and adds its load. The impulse up to a fixed "
        "multiple of the collapse time separates the collapse's load from that. It is "
        "integrated here from timeseries.nc, sampled every `output.every` steps (the "
        "column *I(whole run), sampled* against the step-by-step `wall_impulse` shows the "
        "sampling error); all impulses in Pa s.",
        "",
        f"GCI of the impulse up to {1 + IMPULSE_WINDOW:g} t_c, beside the GCI of the whole-run "
        "`wall_impulse` on the same triplet:",
        "",
        lead + "| gamma | P_inf | R0/dL | I(t <= "
        f"{1 + IMPULSE_WINDOW:g} t_c) | extrapolated ± GCI | whole-run GCI |",
        "|" + "---|" * (6 + multi),
        *summary_rows,
        "",
        "Per case:",
        "",
        *detail,
    ]


def gamma0_paragraph(cube: xr.Dataset) -> list[str]:
    """gamma = 0 against the no-wall reference: the same flow, by symmetry."""
    if 0.0 not in [float(g) for g in cube["standoff"].values]:
        return []
    diffs = {}
    for m in MEASURES:
        wall = cube[m].sel(standoff=0.0).values
        ref = cube[f"{m}_reference"].values
        ok = np.isfinite(wall) & np.isfinite(ref) & (ref != 0)
        if ok.any():
            diffs[m] = float(np.max(np.abs(wall[ok] - ref[ok]) / np.abs(ref[ok])))
    if not diffs:
        return []
    text = ", ".join(f"{MEASURES[m][2]} {d:.1e}" for m, d in diffs.items())
    return ["At gamma = 0 the mirror wall is the plane y = 0 through the cavity centre, the "
            "symmetry plane of the free collapse, so the gamma = 0 cases are the no-wall "
            "reference cases computed again; the largest relative difference between the two "
            f"over all resolutions and pressures is: {text}."
            + (" The impulse, integrated past the collapse, differs most: the two runs "
               "differ by round-off, and the differences grow after the collapse."
               if max(diffs, key=diffs.get) == "wall_impulse" else "")]


def cost_table(cube: xr.Dataset) -> list[str]:
    """Wall-clock time, particles and steps of every case that ran."""
    lines = ["| case | ranks | particles | steps | wall time [s] | status |",
             "|---|---|---|---|---|---|"]
    ranks = int(cube.attrs.get("ranks_per_case", 1))
    total = 0.0
    for suffix in ("_reference", ""):
        st = cube[f"status{suffix}"]
        for at in np.ndindex(*st.shape):
            status = str(st.values[at])
            if status == "skipped":
                continue
            w = float(cube[f"wall_seconds{suffix}"].values[at])
            total += w if math.isfinite(w) else 0.0
            n = float(cube[f"n_particles{suffix}"].values[at])
            s = float(cube[f"n_steps{suffix}"].values[at])
            lines.append(f"| {cube[f'case_name{suffix}'].values[at]} | {ranks} | "
                         f"{n:.0f} | {s:.0f} | {w:.1f} | {status} |")
    lines.append(f"| total | | | | {total:.0f} ({total / 3600:.2f} h) | |")
    return lines


def fixed_viscosity_section(cube: xr.Dataset, cube_path: str, cases: Path) -> list[str]:
    """The target cell again, from the cube of campaigns/wall_convergence_viscosity.toml.

    That campaign scales Monaghan's alpha with R0/dL so that the viscosity it models
    (nu ~ alpha h c0 / 8) is the same on every grid: its triplet measures the
    discretisation error of one model, where the main campaign's fixed alpha also
    changes the model with each refinement.
    """
    rows = triplets(cube)
    windows = cell_windows(cube, cases) if cases.is_dir() else {}
    alphas = []
    for r in (int(x) for x in cube["resolution"].values):
        at = dict(variant=cube["variant"].values[0], standoff=TARGET_CELL[0],
                  p_inf=TARGET_CELL[1], resolution=r)
        name, cid = (str(cube[k].sel(**at).values) for k in ("case_name", "case_id"))
        alpha = math.nan
        summary = cases / f"{name}-{cid}" / "summary.json"
        if summary.is_file():
            import json
            alpha = json.loads(summary.read_text())["config"]["sph"]["alpha"]
        alphas.append(f"{alpha:g} at R0/dL {r}")
    lines = [
        f"Cube `{cube_path}` (campaign `{cube.attrs.get('campaign_name', '?')}`, cases run "
        f"with sphmpi commit(s) {cube.attrs.get('run_git_commits', '?')}): Monaghan alpha = "
        f"{', '.join(alphas)}, so that alpha h, and with it the artificial viscosity "
        "nu ~ alpha h c0 / 8, is the same on every grid (the main campaign keeps alpha = 0.1, "
        "whose viscosity halves with each refinement).",
        "",
        *target_paragraph(rows, windows.get((str(cube["variant"].values[0]), *TARGET_CELL))),
        "",
    ]
    lines += measure_tables(rows, False, "{} at a fixed viscosity:")
    return lines + ["Where the wall impulse accumulates at a fixed viscosity:", "",
                    *impulse_window_section(windows, cases), ""]


def report(cube: xr.Dataset, cube_path: str, figure: str, cases: Path,
           viscosity: tuple[xr.Dataset, str, Path] | None = None) -> str:
    """The markdown page; ``viscosity``: (cube, its path, its case directories) of
    campaigns/wall_convergence_viscosity.toml for the fixed-viscosity section, or None."""
    rows = triplets(cube)
    windows = cell_windows(cube, cases) if cases.is_dir() else {}
    multi = cube.sizes["variant"] > 1
    n_skip = int(cube.attrs.get("n_cases_skipped", 0))
    lines = [
        "# Grid convergence of the wall load",
        "",
        "<!-- generated by workflows/wall_convergence_report.py; do not edit by hand -->",
        "",
        f"Campaign `{cube.attrs.get('campaign_name', '?')}` "
        f"(`{cube.attrs.get('campaign_file', '?')}`): "
        f"{cube.attrs.get('campaign_description', '')}. "
        f"Cube `{cube_path}`: {cube.attrs.get('n_cases_done', '?')} of "
        f"{cube.attrs.get('n_cases', '?')} cases done, {n_skip} matrix points skipped; "
        f"cases run with sphmpi commit(s) {cube.attrs.get('run_git_commits', '?')}.",
        "",
        f"![wall-load measures against resolution]({figure})",
        "",
        "Each row is one triplet of successive resolutions of one wall case, evaluated "
        f"with the grid convergence index procedure of {REFERENCE}: apparent order p, "
        "Richardson-extrapolated value (dL -> 0) and the fine-grid GCI21 (safety factor "
        "1.25) in percent. Celik et al. define the GCI band about the finest value "
        "phi1 (1 ± GCI); it is written here beside the extrapolated value. A triplet that "
        "does not converge monotonically shows its flag instead (oscillatory: the "
        "differences change sign; divergent: they do not shrink; order_out_of_range: "
        "p > 8). The peak wall pressure is that of the 0.01 mm probe, a pointwise "
        "maximum that depends on the resolution; the impulse and the force integrate "
        "over time and along the wall.",
        "",
        "## Which measures converge",
        "",
        *[measure_verdict(rows, m) for m in MEASURES],
        "",
        summary_sentence(rows),
        "",
        finest_triplet_sentence(rows),
        "",
        *target_paragraph(rows, windows.get((str(cube["variant"].values[0]),
                                             *TARGET_CELL))),
        "",
        *gamma0_paragraph(cube),
        "",
        "## Trend against gamma with the GCI shown",
        "",
        "The paper's Fig 4b (Albano & Alexiadis 2021, R0/dL = 40) has the peak wall "
        "pressure rising toward the wall for gamma < 1. Below, at the finest resolution "
        "all three stand-offs share, each value carries the GCI of its 20 / 40 / 80 "
        "triplet; the trend holds against the numerical uncertainty only where the "
        "values rise as gamma falls and neighbouring bands do not overlap.",
        "",
        *trend_paragraph(cube, rows),
        "",
    ]
    lines += measure_tables(rows, multi, "## {}")
    lines += ["## Where the wall impulse accumulates", "",
              *impulse_window_section(windows, cases), ""]
    if viscosity is not None:
        lines += ["## The target cell at a fixed artificial viscosity", "",
                  *fixed_viscosity_section(*viscosity)]
    lines += ["## Cost of the cases", "",
              "Wall-clock time of each run (summary.json `wall_seconds`, on "
              f"{cube.attrs.get('ranks_per_case', '?')} MPI ranks).", "",
              *cost_table(cube), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Write the page; exit code 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cube", help="cube.nc of campaigns/wall_convergence.toml")
    ap.add_argument("-o", "--output", default=str(REPO / "docs" / "results_wall_convergence.md"),
                    help="markdown page to write")
    ap.add_argument("--figure", default="figures/wall_convergence.png",
                    help="the convergence chart, relative to the page")
    ap.add_argument("--cases", default=None,
                    help="the campaign's case directories (default: cases/ beside the cube)")
    ap.add_argument("--fixed-viscosity", default=None, metavar="CUBE",
                    help="cube.nc of campaigns/wall_convergence_viscosity.toml (its cases/ "
                         "beside it): adds the target cell at a fixed artificial viscosity")
    args = ap.parse_args(argv)
    cases = Path(args.cases) if args.cases else Path(args.cube).resolve().parent / "cases"
    viscosity = None
    if args.fixed_viscosity:
        with xr.open_dataset(args.fixed_viscosity, engine="netcdf4") as other:
            viscosity = (other.load(), args.fixed_viscosity,
                         Path(args.fixed_viscosity).resolve().parent / "cases")
    with xr.open_dataset(args.cube, engine="netcdf4") as cube:
        text = report(cube.load(), args.cube, args.figure, cases, viscosity)
    Path(args.output).write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
