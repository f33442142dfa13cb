"""The campaign runner: validation, expansion, resuming, failures, the cube,
and the Snakemake workflow.

The runs use ``campaigns/smoke.toml``-sized cases (R0/dL = 10, R_S = 3 R0,
P_inf = 50 MPa: a few seconds each on one rank). The command is called as
``python -m sphmpi.campaign ...``, which is what ``sphmpi campaign ...``
runs once wired into ``sphmpi.cli``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sphmpi.campaign import check_case, load_campaign, main, parse_campaign
from sphmpi.campaign.cube import aggregate, characteristic_pressure
from sphmpi.campaign.results import collapse_measured, instability_reason
from sphmpi.campaign.runner import CampaignLock
from sphmpi.campaign.spec import CampaignError
from sphmpi.config import TimeConfig, build_config, load_config

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "campaigns" / "smoke.toml"
CAMPAIGN = [sys.executable, "-m", "sphmpi.campaign"]
SNAKEFILE = REPO / "workflows" / "Snakefile"

#: a small campaign; {standoffs} and {extra} filled in per test
SMALL = """
[campaign]
name = "{name}"
ranks = 1
standoff = [{standoffs}]
p_inf = [5e7]
resolution = [10]

[scene]
liquid_radius = 3.0
{extra}
"""


def campaign(*args: object, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m sphmpi.campaign ARGS`` (text output captured)."""
    return subprocess.run([*CAMPAIGN, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def write_campaign(path: Path, name: str, standoffs: str, extra: str = "") -> Path:
    path.write_text(SMALL.format(name=name, standoffs=standoffs, extra=extra))
    return path


def complete_cases(out: Path) -> dict[str, tuple[int, int]]:
    """Case directories holding a summary.json: dirname -> (inode, mtime_ns) of it."""
    found = {}
    for d in (out / "cases").glob("*-*"):
        s = d / "summary.json"
        if s.exists():
            st = s.stat()
            found[d.name] = (st.st_ino, st.st_mtime_ns)
    return found


def processes_mentioning(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text`` (Linux /proc)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if text in (p / "cmdline").read_bytes().replace(b"\0", b" ").decode():
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


SCALARS = ["collapse_time", "collapse_time_ratio", "peak_wall_pressure",
           "peak_wall_pressure_ratio", "max_jet_speed", "wall_seconds", "n_particles",
           "peak_wall_pressure_time", "n_steps"]
REFERENCE_SCALARS = ["collapse_time_reference", "peak_wall_pressure_reference",
                     "max_jet_speed_reference", "wall_seconds_reference",
                     "n_particles_reference"]


# ============================================================================ validation


#: the axes of a valid one-case campaign, for the [[variant]] entries of BAD
_AXES = 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10]'

BAD = [
    ("missing-axis", 'standoff = [0.6]\np_inf = [5e7]', ["needs 'resolution'"]),
    ("typo-key", 'standof = [0.6]\np_inf = [5e7]\nresolution = [10]',
     ["campaign.standof", "did you mean 'standoff'"]),
    ("duplicate", 'standoff = [0.6, 0.6]\np_inf = [5e7]\nresolution = [10]',
     ["campaign.standoff", "more than once"]),
    ("none-listed", 'standoff = ["none"]\np_inf = [5e7]\nresolution = [10]',
     ["reference case is added automatically"]),
    ("resolution-float", 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10.5]',
     ["campaign.resolution", "integers"]),
    ("p-inf-in-mpa", 'standoff = [0.6]\np_inf = [50]\nresolution = [10]',
     ["scene.p_inf", "pascals"]),
    ("wall-outside", 'standoff = [0.6, 4.5]\np_inf = [5e7]\nresolution = [10]',
     ["case g4.5_p50MPa_r10", "scene.standoff", "outside the liquid"]),
    ("axis-in-scene", 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10]\n'
                      '[scene]\nresolution = 20', ["scene.resolution", "campaign axis"]),
    ("bad-fixed-value", 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10]\n'
                        '[sph]\nalpha = 9', ["sph.alpha", "[0, 5]"]),
    ("unknown-section", 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10]\n'
                        '[outptu]\nevery = 3', ["'outptu'", "did you mean 'output'"]),
    ("output-dir", 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10]\n'
                   '[output]\ndir = "x"', ["output.dir", "--out"]),
    ("patch-no-match", 'standoff = [0.6]\np_inf = [5e7]\nresolution = [10]\n'
                       '[[patch]]\nwhere = {standoff = 0.7}\ntime.cfl = 0.1',
     ["patch 1", "matches no case"]),
    ("bad-ranks", 'ranks = 0\nstandoff = [0.6]\np_inf = [5e7]\nresolution = [10]',
     ["campaign.ranks"]),
    ("empty-p-inf", 'standoff = []\np_inf = []\nresolution = [10]', ["campaign.p_inf", "empty"]),
    # the method-variant axis
    ("variant-bad-name", f'{_AXES}\n[[variant]]\nname = "a b"', ["variant 1", "name = 'a b'"]),
    ("variant-no-name", f'{_AXES}\n[[variant]]\nsph.alpha = 1.0', ["variant 1", "name = None"]),
    ("variant-duplicate", f'{_AXES}\n[[variant]]\nname = "x"\n[[variant]]\nname = "x"',
     ["variant name 'x'", "more than once"]),
    ("variant-unknown-key", f'{_AXES}\n[[variant]]\nname = "x"\nkernel = "lucy"',
     ["unknown key 'kernel' in variant 'x'", "sph.kernel"]),
    ("variant-unknown-setting", f'{_AXES}\n[[variant]]\nname = "x"\nsph.kernal = "lucy"',
     ["'sph.kernal' in variant 'x'", "did you mean 'kernel'"]),
    ("variant-unknown-section", f'{_AXES}\n[[variant]]\nname = "x"\nsp.kernel = "lucy"',
     ["unknown key 'sp' in variant 'x'", "did you mean 'sph'"]),
    ("variant-axis", f'{_AXES}\n[[variant]]\nname = "x"\nscene.resolution = 20',
     ["scene.resolution in variant 'x'", "campaign axis"]),
    ("variant-bad-value", f'{_AXES}\n[[variant]]\nname = "x"\nsph.alpha = 9',
     ["case nowall_p50MPa_r10 (variant 'x')", "sph.alpha"]),
    ("variant-bad-preset", f'{_AXES}\n[[variant]]\nname = "x"\npreset = "papr"',
     ["variant 'x'", "did you mean 'paper'"]),
    ("variant-not-array", f'{_AXES}\n[variant]\nname = "x"', ["array of tables"]),
    # [[skip]]
    ("skip-unknown-axis", f'{_AXES}\n[[skip]]\nwhere = {{resolutoin = 10}}',
     ["skip 1: where.resolutoin is not an axis", "did you mean 'resolution'"]),
    ("skip-no-match", f'{_AXES}\n[[skip]]\nwhere = {{resolution = 20}}',
     ["skip 1", "matches no case"]),
    ("skip-no-where", f'{_AXES}\n[[skip]]\nresolution = 10', ["skip 1", "unknown key"]),
    ("skip-everything", f'{_AXES}\n[[skip]]\nwhere = {{p_inf = 5e7}}', ["leave no case"]),
    ("skip-reference-only", f'{_AXES}\n[[skip]]\nwhere = {{standoff = "none"}}',
     ["no-wall reference nowall_p50MPa_r10", "keeps g0.6_p50MPa_r10"]),
    ("patch-unknown-variant", f'{_AXES}\n[[variant]]\nname = "x"\n[[variant]]\nname = "y"\n'
                              '[[patch]]\nwhere = {variant = "z"}\ntime.cfl = 0.1',
     ["patch 1", "where.variant = 'z' names no variant", "x, y"]),
]


@pytest.mark.parametrize("body,expect", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_campaign_is_one_line_exit_2_nothing_written(tmp_path: Path, capsys,
                                                         body: str, expect: list[str]) -> None:
    f = tmp_path / "c.toml"
    f.write_text(f'[campaign]\nname = "bad"\n{body}\n')
    out = tmp_path / "out"
    rc = main(["run", str(f), "--out", str(out)])
    err = capsys.readouterr()
    assert rc == 2
    assert err.out == ""
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sphmpi: error:"), err.err
    for text in expect:
        assert text in lines[0]
    assert not out.exists()


def test_bad_options_exit_2(tmp_path: Path, capsys) -> None:
    for args in (["run", str(SMOKE), "--jobs", "0"], ["run", str(SMOKE), "--ranks", "0"],
                 ["run", str(SMOKE), "--mpiexec", "no-such-mpiexec"],
                 ["run", str(tmp_path / "missing.toml")], ["aggregate", str(tmp_path)]):
        assert main([*args, "--out", str(tmp_path / "o")] if args[0] == "run" else args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("sphmpi: error:"), err
    assert not (tmp_path / "o").exists()


# ============================================================================ expansion


def test_expansion_names_ids_references(tmp_path: Path) -> None:
    camp = load_campaign(SMOKE)
    names = [c.name for c in camp.cases]
    assert names == ["nowall_p50MPa_r10", "g0.6_p50MPa_r10", "g1.2_p50MPa_r10"]
    assert [c.reference for c in camp.cases] == [True, False, False]
    assert all(len(c.id) == 10 and c.dirname == f"{c.name}-{c.id}" for c in camp.cases)
    assert len({c.id for c in camp.cases}) == 3
    # stable: the same file gives the same ids; a setting that changes results changes them,
    # --ranks, output.progress_seconds, output.checkpoint_every and output.snapshot_mirror
    # do not
    again = load_campaign(SMOKE, ranks=2)
    assert [c.id for c in again.cases] == [c.id for c in camp.cases]
    text = SMOKE.read_text()
    for extra in ("progress_seconds = 1.0", 'checkpoint_every = "600s"',
                  "snapshot_mirror = false"):
        assert [c.id for c in parse_campaign(text + f"[output]\n{extra}\n").cases] \
            == [c.id for c in camp.cases]
    changed = parse_campaign(text.replace("liquid_radius = 3.0", "liquid_radius = 3.5"))
    assert not {c.id for c in changed.cases} & {c.id for c in camp.cases}
    # the case file is a complete scene that sphmpi run reads back to the same settings
    for case in camp.cases:
        path = tmp_path / f"{case.name}.toml"
        path.write_text(case.scene_toml())
        assert case.matches(load_config(path).to_dict()) == ""
    assert camp.case("none", 5e7, 10).reference


def test_predictor_integrator_keeps_the_identity_of_runs_made_before_the_key() -> None:
    """time.integrator was added with the symplectic default; a case on the predictor
    (the integrator of every earlier run) matches a summary that has no such key, and
    keeps its id, so the paper preset's campaigns stay valid; the default does not."""
    text = SMOKE.read_text()
    paper = parse_campaign(text.replace('name = "smoke"', 'name = "smoke"\npreset = "paper"'))
    for case in paper.cases:
        old = case.config.to_dict()
        assert old["time"].pop("integrator") == "predictor"
        assert case.matches(old) == ""
    default = load_campaign(SMOKE).cases[0]
    old = default.config.to_dict()
    old["time"].pop("integrator")
    assert "time.integrator missing" in default.matches(old)
    # changing the integrator of a case changes its id
    pred = parse_campaign(text + '[time]\nintegrator = "predictor"\n')
    assert not {c.id for c in pred.cases} & {c.id for c in load_campaign(SMOKE).cases}


def test_order_only_keys_do_not_change_a_case() -> None:
    """sph.skin, parallel.axis, parallel.rebalance_threshold and parallel.balance change
    only the order of the sums: a case keeps its id whatever they are, and a run made
    with other values of them counts as the case's result; any other key changes the
    id."""
    text = SMOKE.read_text()
    default = load_campaign(SMOKE).cases
    tuned = parse_campaign(text + '[sph]\nskin = 0.6\n[parallel]\naxis = "y"\n'
                           'rebalance_threshold = 0.1\nbalance = "work"\n').cases
    assert [c.id for c in tuned] == [c.id for c in default]
    assert default[0].matches(tuned[0].config.to_dict()) == ""
    other = parse_campaign(text + "[sph]\nalpha = 0.2\n").cases
    assert not {c.id for c in other} & {c.id for c in default}


def test_patch_applies_to_matching_cases_only() -> None:
    text = SMALL.format(name="p", standoffs="0.6, 1.2",
                        extra="[[patch]]\nwhere = {standoff = [0.6, \"none\"]}\n"
                              "time.cfl = 0.2\n")
    camp = parse_campaign(text)
    cfl = {c.name: c.config.time.cfl for c in camp.cases}
    assert cfl == {"nowall_p50MPa_r10": 0.2, "g0.6_p50MPa_r10": 0.2,
                   "g1.2_p50MPa_r10": TimeConfig.cfl}


#: gamma 0.6 / 1.2 x 5 / 50 MPa x R0/dL 10 / 20, R0/dL 20 only for gamma 1.2 at 5 MPa
#: (and its reference)
SKIPPING = SMALL.format(name="skips", standoffs="0.6, 1.2", extra="").replace(
    "p_inf = [5e7]", "p_inf = [5e6, 5e7]").replace("resolution = [10]", "resolution = [10, 20]") \
    + ("[[skip]]\nwhere = {resolution = 20, p_inf = 5e7}\n"
       "[[skip]]\nwhere = {resolution = 20, p_inf = 5e6, standoff = 0.6}\n")


def test_skip_leaves_the_matching_cells_out_and_keeps_the_others_ids() -> None:
    full = parse_campaign(SKIPPING.split("[[skip]]")[0])
    camp = parse_campaign(SKIPPING)
    assert [c.name for c in camp.cases] == [
        "nowall_p5MPa_r10", "g0.6_p5MPa_r10", "g1.2_p5MPa_r10",
        "nowall_p50MPa_r10", "g0.6_p50MPa_r10", "g1.2_p50MPa_r10",
        "nowall_p5MPa_r20", "g1.2_p5MPa_r20"]
    # a skip changes which cases exist, never what a case is
    assert {c.name: c.id for c in camp.cases} \
        == {c.name: c.id for c in full.cases if c.name in {k.name for k in camp.cases}}
    # the reference goes where 'where' names no standoff, stays where it names wall ones
    assert camp.skipped == (("default", 0.6, 5e6, 20),
                            ("default", "none", 5e7, 20), ("default", 0.6, 5e7, 20),
                            ("default", 1.2, 5e7, 20))
    assert camp.is_skipped(0.6, 5e6, 20) and camp.is_skipped("none", 5e7, 20)
    assert not camp.is_skipped(1.2, 5e6, 20) and not camp.is_skipped(0.6, 5e6, 10)
    with pytest.raises(KeyError, match="skip"):
        camp.case(0.6, 5e6, 20)
    assert camp.case(1.2, 5e6, 20).resolution == 20


def test_skip_error_names_the_file() -> None:
    with pytest.raises(CampaignError, match=r"campaign file 'x\.toml': skip 3: where\.gamma"):
        parse_campaign(SKIPPING + "[[skip]]\nwhere = {gamma = 0.6}\n", "x.toml")


def test_cube_marks_skipped_cells_and_converges_on_the_finest_three_with_a_value(
        tmp_path: Path) -> None:
    # R0/dL 10 / 20 / 40 / 80 with 80 skipped for gamma 0.6: the impulse follows
    # I = I0 (1 + (10/res)^2) exactly on the resolutions each triplet should use, and is
    # off that law at R0/dL 10 for gamma 1.2, whose triplet is 20 / 40 / 80
    text = (SMALL.format(name="skipcube", standoffs="0.6, 1.2", extra="")
            .replace("resolution = [10]", "resolution = [10, 20, 40, 80]")
            + "[[skip]]\nwhere = {resolution = 80, standoff = 0.6}\n")
    (tmp_path / "campaign.toml").write_text(text)
    camp = parse_campaign(text, str(tmp_path / "campaign.toml"))
    impulse0 = 2.0e3
    for case in camp.cases:
        law = impulse0 * (1.0 + (10.0 / case.resolution) ** 2)
        off = case.standoff == 1.2 and case.resolution == 10
        _write_synthetic_case(tmp_path / "cases" / case.dirname, case, {
            "status": "done", "collapse_time": 2.0e-6, "last_loud_time": 2.1e-6,
            "wall_impulse": 3.0 * law if off else law})
    _, cube = aggregate(tmp_path, campaign=camp)
    at = cube.sel(variant="default", p_inf=5e7)
    assert at["status"].sel(standoff=0.6, resolution=80).item() == "skipped"
    assert np.isnan(at["wall_impulse"].sel(standoff=0.6, resolution=80).item())
    assert at["status"].sel(standoff=1.2, resolution=80).item() == "done"
    assert at["status_reference"].sel(resolution=80).item() == "done"
    assert cube.attrs["n_cases_skipped"] == 1 and cube.attrs["n_cases"] == 11
    for g in (0.6, 1.2):
        assert at["wall_impulse_convergence"].sel(standoff=g).item() == "converged"
        assert at["wall_impulse_order"].sel(standoff=g).item() == pytest.approx(2.0)
        assert at["wall_impulse_extrapolated"].sel(standoff=g).item() \
            == pytest.approx(impulse0)
    # the GCI is relative to the finest value of each triplet: 40 for 0.6, 80 for 1.2
    gci = {g: at["wall_impulse_gci"].sel(standoff=g).item() for g in (0.6, 1.2)}
    for g, fine in ((0.6, 40), (1.2, 80)):
        phi1, phi2 = impulse0 * (1 + (10 / fine) ** 2), impulse0 * (1 + (20 / fine) ** 2)
        assert gci[g] == pytest.approx(1.25 * abs(phi1 - phi2) / phi1 / 3.0)


def test_runner_does_not_wait_for_skipped_cells(tmp_path: Path) -> None:
    f = write_campaign(tmp_path / "s.toml", "skiprun", "0.6, 1.2",
                       "[[skip]]\nwhere = {standoff = 1.2}\n")
    out = tmp_path / "skiprun"
    dry = campaign("run", f, "--out", out, "--dry-run")
    assert dry.returncode == 0, dry.stderr
    assert "skipped: standoff 1.2, p_inf 5e+07 Pa, resolution 10" in dry.stdout
    r = campaign("run", f, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "2 cases" in r.stderr and "1 left out by [[skip]]" in r.stderr
    state = json.loads((out / "state.json").read_text())
    assert sorted(e["status"] for e in state["cases"].values()) == ["done", "done"]
    with xr.open_dataset(out / "cube.nc") as cube:
        status = cube["status"].sel(variant="default", p_inf=5e7, resolution=10)
        assert status.sel(standoff=0.6).item() == "done"
        assert status.sel(standoff=1.2).item() == "skipped"
    # complete: a re-run has nothing to do
    again = campaign("run", f, "--out", out)
    assert again.returncode == 0 and "0 to run" in again.stderr, again.stderr


# ============================================================================ variants


def _ids(text: str) -> dict[str, str]:
    return {c.name: c.id for c in parse_campaign(text).cases}


def _expected_id(layers: dict) -> str:
    """A case id computed without the campaign machinery: SHA-256 of the resolved config."""
    cfg = build_config(layers).to_dict()
    for section, key in (("output", "dir"), ("output", "progress_seconds"),
                         ("output", "checkpoint_every"), ("output", "snapshot_mirror")):
        cfg[section].pop(key)
    if cfg["scene"]["fine_radius"] == "none":  # a key added later, absent at its legacy value
        cfg["scene"].pop("fine_radius")
    if cfg["sph"]["wall_tension"] is True:  # the same (the wall of the runs before the key)
        cfg["sph"].pop("wall_tension")
    if cfg["sph"]["tension"] == "tait":  # the same (the liquid before the tension model)
        cfg["sph"].pop("tension")
    if cfg["sph"]["vapour_pressure"] == 2.34e3:
        cfg["sph"].pop("vapour_pressure")
    cfg["sph"]["skin"] = 0.3  # an order-only key, at its canonical value
    cfg["parallel"].pop("balance")  # order-only and added later: absent whatever its value
    text = json.dumps(cfg, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def test_no_variant_means_one_default_variant_same_names_and_ids() -> None:
    text = SMOKE.read_text()
    camp = parse_campaign(text)
    assert camp.variant_names == ("default",)
    assert {c.variant for c in camp.cases} == {"default"}
    # with no variant axis, ids are the hash of the resolved configuration alone
    for case in camp.cases:
        want = _expected_id({"scene": {"liquid_radius": 3.0, "standoff": case.standoff,
                                       "p_inf": case.p_inf, "resolution": case.resolution}})
        assert case.id == want, case.name
    # one explicit, empty variant: the same cases, unprefixed names, same ids
    assert _ids(text + '[[variant]]\nname = "default"\n') == _ids(text)
    # several variants: prefixed names; a variant's ids equal those of the campaign with
    # its settings as fixed tables (the id depends on the settings, not on how they came)
    two = text + ('[[variant]]\nname = "default"\n[[variant]]\nname = "visc"\n'
                  "sph.alpha = 1.0\n")
    ids = _ids(two)
    assert ids == {**{f"default_{n}": i for n, i in _ids(text).items()},
                   **{f"visc_{n}": i for n, i in _ids(text + "[sph]\nalpha = 1.0\n").items()}}
    assert len(set(ids.values())) == 6


def test_variant_layering_order() -> None:
    # defaults -> campaign preset -> fixed tables -> variant preset -> variant settings
    # -> matching patches -> axes
    text = SMALL.format(name="layers", standoffs="0.6, 1.2",
                        extra="[sph]\nalpha = 0.7\n[time]\ncfl = 0.3\n").replace(
        "ranks = 1", 'ranks = 1\npreset = "paper"')
    text += ('[[variant]]\nname = "plain"\n'
             '[[variant]]\nname = "mixed"\npreset = "paper"\nsph.kernel = "cubic_spline"\n'
             'time.dt = "cfl"\n'
             '[[patch]]\nwhere = {variant = "mixed", standoff = 0.6}\nsph.kernel = "lucy"\n'
             '[[patch]]\nwhere = {variant = ["plain", "mixed"], standoff = "none"}\n'
             "time.cfl = 0.1\n")
    camp = parse_campaign(text)
    assert camp.variant_names == ("plain", "mixed")
    got = {c.name: (c.config.sph.kernel, c.config.sph.alpha, c.config.time.dt,
                    c.config.time.cfl, c.config.scene.boundary, c.config.scene.standoff)
           for c in camp.cases}
    assert got == {
        # campaign preset (lucy, dt 1e-10, fixed shell), fixed tables over it (alpha, cfl)
        "plain_nowall_p50MPa_r10": ("lucy", 0.7, 1e-10, 0.1, "fixed_shell", "none"),
        "plain_g0.6_p50MPa_r10": ("lucy", 0.7, 1e-10, 0.3, "fixed_shell", 0.6),
        "plain_g1.2_p50MPa_r10": ("lucy", 0.7, 1e-10, 0.3, "fixed_shell", 1.2),
        # the variant's preset over the fixed tables (alpha 1, cfl 0.25), its settings
        # over its preset (kernel, dt), a patch over the variant (lucy at 0.6), the axes last
        "mixed_nowall_p50MPa_r10": ("cubic_spline", 1.0, "cfl", 0.1, "fixed_shell", "none"),
        "mixed_g0.6_p50MPa_r10": ("lucy", 1.0, "cfl", 0.25, "fixed_shell", 0.6),
        "mixed_g1.2_p50MPa_r10": ("cubic_spline", 1.0, "cfl", 0.25, "fixed_shell", 1.2),
    }
    assert camp.case(0.6, 5e7, 10, "mixed").config.sph.kernel == "lucy"
    with pytest.raises(KeyError):
        camp.case(0.6, 5e7, 10)  # two variants: say which


def test_reference_only_campaign() -> None:
    text = SMALL.format(name="refs", standoffs="", extra="").replace(
        "p_inf = [5e7]", "p_inf = [5e6, 5e7]")
    camp = parse_campaign(text + '[[variant]]\nname = "a"\n[[variant]]\nname = "b"\n'
                                 "sph.alpha = 1.0\n")
    assert camp.standoffs == ()
    assert [c.name for c in camp.cases] == ["a_nowall_p5MPa_r10", "a_nowall_p50MPa_r10",
                                            "b_nowall_p5MPa_r10", "b_nowall_p50MPa_r10"]
    assert all(c.reference for c in camp.cases)


def test_cube_of_missing_variant_cases(tmp_path: Path) -> None:
    # aggregation without any run: the variant dimension, descriptions, all missing/NaN,
    # and a campaign of reference cases only (standoff dimension of length 0) writes
    text = SMALL.format(name="miss", standoffs="", extra="")
    text += ('[[variant]]\nname = "b"\ndescription = "second in the file"\n'
             '[[variant]]\nname = "a"\n')
    (tmp_path / "campaign.toml").write_text(text)
    path, _ = aggregate(tmp_path)
    with xr.open_dataset(path) as cube:
        assert cube.sizes["variant"] == 2 and cube.sizes["standoff"] == 0
        assert cube["variant"].values.tolist() == ["b", "a"]  # file order, not sorted
        assert cube["variant_description"].values.tolist() == ["second in the file", ""]
        assert cube["status_reference"].values.ravel().tolist() == ["missing", "missing"]
        assert np.isnan(cube["core_seconds_reference"].values).all()
        assert cube["collapse_time"].dims == ("variant", "standoff", "p_inf", "resolution")


def test_instability_reason_from_summary() -> None:
    assert instability_reason({"status": "unstable", "instability": {
        "reason": "density_bounds", "step": 12, "time": 1e-7, "x": 0.0, "y": 1e-5}}) \
        == "density_bounds"
    assert instability_reason({"status": "unstable"}) == ""  # an older solver: no entry
    assert instability_reason({"instability": None}) == ""
    assert instability_reason(None) == ""


def _unstable_summary(t_c: float | None, last_loud: float | None, t_u: float) -> dict:
    return {"status": "unstable", "collapse_time": t_c, "last_loud_time": last_loud,
            "instability": {"reason": "density_bounds", "time": t_u}}


def test_collapse_measured_only_when_the_instability_came_after_the_loads() -> None:
    assert collapse_measured(_unstable_summary(2.0e-6, 2.1e-6, 2.5e-6))
    # between the collapse and the end of the loud interval: the peak may be the blow-up's
    assert not collapse_measured(_unstable_summary(2.0e-6, 2.1e-6, 2.05e-6))
    assert not collapse_measured(_unstable_summary(None, 1.0e-6, 2.5e-6))  # no collapse
    assert not collapse_measured(_unstable_summary(2.0e-6, None, 2.5e-6))  # older solver
    done = _unstable_summary(2.0e-6, 2.1e-6, 2.5e-6) | {"status": "done"}
    assert not collapse_measured(done) and not collapse_measured(None)


def _write_synthetic_case(case_dir: Path, case, summary: dict) -> None:
    """summary.json and timeseries.nc of ``case`` as the solver writes them."""
    from sphmpi.io import write_summary, write_timeseries

    t = np.linspace(0.0, 3e-6, 50)
    r_eq = np.linspace(case.config.scene.cavity_radius, 0.0, 50)
    series = {"time": t, "equivalent_radius": r_eq, "void_area": math.pi * r_eq**2,
              "wall_probe_pressure": np.full_like(t, case.p_inf),
              "jet_speed": np.zeros_like(t)}
    case_dir.mkdir(parents=True)
    write_timeseries(case_dir / "timeseries.nc", series, case.config.to_dict(), {})
    write_summary(case_dir / "summary.json", {
        "peak_wall_pressure": 3e8, "peak_wall_pressure_time": 2.02e-6, "max_jet_speed": 250.0,
        "rayleigh_plesset_collapse_time": 1.9e-6, "n_particles": 1000, "n_steps": 500,
        "wall_seconds": 2.0, "ranks": case.ranks, "message": "", "config": case.config.to_dict(),
        **summary})


def test_cube_keeps_an_unstable_run_that_measured_its_collapse(tmp_path: Path) -> None:
    # gamma 1.0 goes unstable in the rebound (kept, status unstable); gamma 1.2 goes
    # unstable before its loads are over (NaN); the reference is done
    from sphmpi.study.accuracy import accuracy_dataset

    text = SMALL.format(name="late", standoffs="1.0, 1.2", extra="")
    (tmp_path / "campaign.toml").write_text(text)
    camp = parse_campaign(text, str(tmp_path / "campaign.toml"))
    for case in camp.cases:
        if case.reference:
            summary = {"status": "done", "collapse_time": 1.95e-6, "last_loud_time": 2.0e-6}
        elif case.standoff == 1.0:
            summary = _unstable_summary(2.1e-6, 2.15e-6, 2.6e-6)
        else:
            summary = _unstable_summary(2.2e-6, 2.3e-6, 2.25e-6)
        _write_synthetic_case(tmp_path / "cases" / case.dirname, case, summary)
    _, cube = aggregate(tmp_path, campaign=camp)
    late, early = (cube.sel(variant="default", p_inf=5e7, resolution=10, standoff=g)
                   for g in (1.0, 1.2))
    assert late["status"].item() == early["status"].item() == "unstable"
    assert late["instability_time"].item() == pytest.approx(2.6e-6)
    assert early["instability_time"].item() == pytest.approx(2.25e-6)
    assert late["collapse_time"].item() == pytest.approx(2.1e-6)
    assert late["peak_wall_pressure"].item() == pytest.approx(3e8)
    assert late["collapse_time_ratio"].item() == pytest.approx(2.1 / 1.95)
    assert np.isfinite(late["equivalent_radius_ratio"].values).any()
    for name in ("collapse_time", "peak_wall_pressure", "max_jet_speed", "core_seconds"):
        assert np.isnan(early[name].item()), name
    assert np.isnan(cube["instability_time_reference"].values).all()
    assert cube["instability_time"].attrs["units"] == "s"
    # the accuracy study scores done runs only
    study = accuracy_dataset(camp, tmp_path, cube)
    assert np.isnan(study["peak_wall_pressure"].sel(standoff=1.0).values).all()
    assert np.isnan(study["cost_core_seconds"].values).all()


@pytest.mark.slow
def test_variant_cube_runs(tmp_path: Path) -> None:
    # two variants x (reference + gamma 1.2): every variable has the leading variant
    # dimension, the ratio uses the same variant's reference, cost = run's numbers
    extra = ('[[variant]]\nname = "default"\n[[variant]]\nname = "visc"\n'
             'description = "alpha 1"\nsph.alpha = 1.0\n')
    f = write_campaign(tmp_path / "v.toml", "var", "1.2", extra)
    out = tmp_path / "var"
    r = campaign("run", f, "--out", out)
    assert r.returncode == 0, r.stderr
    camp = load_campaign(f)
    with xr.open_dataset(out / "cube.nc") as cube:
        assert cube["variant"].values.tolist() == ["default", "visc"]
        for name, var in cube.data_vars.items():
            assert var.dims[0] == "variant", name
        assert (cube["status"].values == "done").all()
        assert (cube["instability_reason"].values == "").all()
        for v in ("default", "visc"):
            c = cube.sel(variant=v).squeeze()
            case = camp.case(1.2, 5e7, 10, v)
            assert c["case_name"].item() == f"{v}_g1.2_p50MPa_r10"
            s = json.loads((out / "cases" / case.dirname / "summary.json").read_text())
            assert s["config"]["sph"]["alpha"] == (1.0 if v == "visc" else 0.1)
            assert c["collapse_time"].item() == pytest.approx(s["collapse_time"])
            assert c["core_seconds"].item() == pytest.approx(s["wall_seconds"] * s["ranks"])
            assert c["particle_steps"].item() == s["n_particles"] * s["n_steps"]
            assert c["collapse_time_ratio"].item() == pytest.approx(
                c["collapse_time"].item() / c["collapse_time_reference"].item())
        # the viscosity changes the collapse: the variants are really different runs
        t = cube["collapse_time"].squeeze().values
        assert t[0] != t[1]


def test_characteristic_pressure() -> None:
    # p_c = c0 sqrt(rho0 P_inf): 105 MPa for water at 5 MPa
    assert characteristic_pressure(5e6, 1000.0, 1484.0) == pytest.approx(1.0493e8, rel=1e-4)
    assert np.allclose(characteristic_pressure(np.array([5e6, 5e7]), 1000.0, 1484.0),
                       1484.0 * np.sqrt(1000.0 * np.array([5e6, 5e7])))


def test_second_runner_refuses(tmp_path: Path) -> None:
    out = tmp_path / "smoke"
    out.mkdir()
    with CampaignLock(out):
        r = campaign("run", SMOKE, "--out", out, timeout=60)
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "in use by another runner" in err[0]
    assert f"pid {os.getpid()}" in err[0]
    assert not (out / "cases").exists() or not any((out / "cases").glob("*-*"))


# ============================================================================ runs


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """campaigns/smoke.toml run once with --jobs 2: (campaign dir, wall seconds)."""
    out = tmp_path_factory.mktemp("smoke") / "smoke"
    t0 = time.perf_counter()
    r = campaign("run", SMOKE, "--jobs", "2", "--out", out)
    assert r.returncode == 0, r.stderr
    return out, time.perf_counter() - t0


@pytest.mark.slow
def test_case_checks_from_many_threads_do_not_crash(smoke_run: tuple[Path, float]) -> None:
    """The runner checks finished cases from its worker threads; HDF5 in the pip wheels
    is not thread-safe, and before check_case took results.HDF5_LOCK four threads
    checking these three cases segfaulted (or bus-errored) in 3 of 3 tries (and a
    --jobs 2 campaign test failed with exit -11 about once in ten). In a subprocess,
    so that a crash fails this test and not the whole pytest session."""
    out, _ = smoke_run
    code = (
        "import sys, threading\n"
        "from pathlib import Path\n"
        "from sphmpi.campaign import check_case, load_campaign\n"
        "camp = load_campaign(sys.argv[1]); out = Path(sys.argv[2])\n"
        "bad = []\n"
        "def work():\n"
        "    for _ in range(5):\n"
        "        for c in camp.cases:\n"
        "            chk = check_case(c, out / 'cases' / c.dirname)\n"
        "            bad.extend([chk.message] if not chk.ok else [])\n"
        "ts = [threading.Thread(target=work) for _ in range(4)]\n"
        "[t.start() for t in ts]; [t.join() for t in ts]\n"
        "sys.exit(1 if bad else 0)\n")
    r = subprocess.run([sys.executable, "-c", code, str(SMOKE), str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])


def test_smoke_cube_is_complete_and_finite(smoke_run: tuple[Path, float]) -> None:
    out, _ = smoke_run
    with xr.open_dataset(out / "cube.nc") as cube:
        assert dict(cube.sizes) == {"variant": 1, "standoff": 2, "p_inf": 1, "resolution": 1,
                                    "time": cube.sizes["time"], "x": 241}
        assert cube["variant"].values.tolist() == ["default"]
        cube = cube.squeeze("variant", drop=True)
        assert cube["standoff"].values.tolist() == [0.6, 1.2]
        assert (cube["status"].values == "done").all()
        assert (cube["status_reference"].values == "done").all()
        for name in SCALARS + REFERENCE_SCALARS + ["characteristic_pressure"]:
            assert np.isfinite(cube[name].values).all(), name
        # the wall delays the collapse: t_gamma/t_inf > 1
        assert (cube["collapse_time_ratio"].values > 1.0).all()
        assert np.allclose(cube["collapse_time_ratio"],
                           cube["collapse_time"] / cube["collapse_time_reference"])
        p_c = 1484.0 * math.sqrt(1000.0 * 5e7)
        assert float(cube["characteristic_pressure"][0]) == pytest.approx(p_c)
        assert np.allclose(cube["peak_wall_pressure_ratio"], cube["peak_wall_pressure"] / p_c)
        # histories on t/t_inf: finite over the collapse, peak close to the summary's peak
        for name in ("wall_probe_pressure", "wall_probe_pressure_reference",
                     "equivalent_radius_ratio", "jet_speed", "wall_force"):
            h = cube[name].sel(time=slice(0.0, 1.0))
            assert np.isfinite(h.values).all(), name
        # the load's footprint on the wall: finite over the line, symmetric, loaded under
        # the cavity (the peak profile reaches the probe's peak there)
        for name in ("peak_wall_pressure_profile", "wall_impulse_profile"):
            prof = cube[name].isel(x=slice(4, -4)).values  # |x| <= 2.9 R0
            assert np.isfinite(prof).all(), name
            np.testing.assert_allclose(prof, prof[..., ::-1], rtol=1e-9,
                                       atol=1e-9 * np.abs(prof).max(), err_msg=name)
        centre = cube["peak_wall_pressure_profile"].sel(x=0.0, method="nearest")
        assert (centre.values > 2 * 5e7).all()
        assert (cube["wall_impulse_profile"].sel(x=0.0, method="nearest").values > 0).all()
        r0 = cube["equivalent_radius_ratio_reference"].sel(time=0.0).item()
        assert r0 == pytest.approx(1.0, abs=0.05)
        assert cube["time"].attrs["units"] == "1" and "t_inf" in cube["time"].attrs["long_name"]
        # CF units and long_name everywhere; provenance
        for name, var in cube.variables.items():
            assert "long_name" in var.attrs, name
            if var.dtype.kind in "fi":
                assert "units" in var.attrs, name
        for key in ("sphmpi_version", "git_commit", "campaign_toml", "campaign_name",
                    "characteristic_pressure", "Conventions"):
            assert key in cube.attrs, key
        assert cube.attrs["campaign_toml"] == SMOKE.read_text()
        assert cube.attrs["scene_geometry"] == "planar"
        assert "cylindrical cavity" in cube.attrs["title"]
        assert cube.attrs["n_cases_done"] == cube.attrs["n_cases"] == 3
        # the runs' commit, from each case's summary.json (this checkout's)
        from sphmpi.io.provenance import git_commit
        assert cube.attrs["run_git_commits"] == git_commit()
        summary = json.loads(next((out / "cases").glob("g*/summary.json")).read_text())
        assert summary["git_commit"] == git_commit()
    state = json.loads((out / "state.json").read_text())
    assert {e["status"] for e in state["cases"].values()} == {"done"}
    assert not any((out / "cases" / ".tmp").iterdir())


@pytest.mark.slow
def test_rerun_skips_complete_cases_and_aggregate_is_reproducible(
        smoke_run: tuple[Path, float], tmp_path: Path) -> None:
    out, _ = smoke_run
    before = complete_cases(out)
    r = campaign("run", SMOKE, "--out", out, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "3 already complete, 0 to run" in r.stderr
    assert complete_cases(out) == before
    # aggregate again into another file: same data
    r = campaign("aggregate", out, "--output", tmp_path / "again.nc", timeout=120)
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(out / "cube.nc") as a, xr.open_dataset(tmp_path / "again.nc") as b:
        xr.testing.assert_identical(a.drop_attrs(deep=False), b.drop_attrs(deep=False))
    # a case removed: missing, NaN, and the ratios that need it NaN too
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    ref = next((copy / "cases").glob("nowall_*"))
    shutil.rmtree(ref)
    r = campaign("aggregate", copy, timeout=120)
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(copy / "cube.nc") as cube:
        assert cube["status_reference"].values.ravel().tolist() == ["missing"]
        assert np.isnan(cube["collapse_time_reference"].values).all()
        assert np.isnan(cube["collapse_time_ratio"].values).all()
        assert np.isfinite(cube["collapse_time"].values).all()
        assert np.isnan(cube["wall_probe_pressure"].values).all()  # no t_inf, no t/t_inf axis


@pytest.mark.slow
def test_sigkill_mid_campaign_then_resume(tmp_path: Path) -> None:
    f = write_campaign(tmp_path / "kill.toml", "kill", "0.6, 1.2, 1.5")
    out = tmp_path / "kill"
    n_total = 4
    proc = subprocess.Popen([*CAMPAIGN, "run", str(f), "--out", str(out)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(complete_cases(out)) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, "the runner ended before it was killed"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    at_kill = complete_cases(out)
    assert 2 <= len(at_kill) < n_total, at_kill
    # the watchdog stops the orphaned case in flight
    deadline = time.monotonic() + 20
    while processes_mentioning(str(out / "cases")) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_mentioning(str(out / "cases")) == []
    assert not (out / "cube.nc").exists()
    r = campaign("run", f, "--out", out)
    assert r.returncode == 0, r.stderr
    assert f"{len(at_kill)} already complete, {n_total - len(at_kill)} to run" in r.stderr
    after = complete_cases(out)
    assert len(after) == n_total
    for name, stamp in at_kill.items():  # not re-run, not rewritten
        assert after[name] == stamp, name
    state = json.loads((out / "state.json").read_text())
    for name in at_kill:
        assert state["cases"][name]["runs"] == 1
    with xr.open_dataset(out / "cube.nc") as cube:
        assert (cube["status"].values == "done").all()
        assert (cube["status_reference"].values == "done").all()
        for name in SCALARS + REFERENCE_SCALARS:
            assert np.isfinite(cube[name].values).all(), name
    assert not any((out / "cases" / ".tmp").iterdir())


@pytest.mark.slow
def test_failing_case_others_complete_exit_1(tmp_path: Path) -> None:
    # valid settings that make the gamma = 0.6 case stop before it collapses: it is
    # given 1.01 Rayleigh-Plesset times while the wall delays its collapse by ~25%
    extra = "[[patch]]\nwhere = {standoff = 0.6}\ntime.max_time_factor = 1.01\n"
    f = write_campaign(tmp_path / "fail.toml", "fail", "0.6, 1.2", extra)
    out = tmp_path / "fail"
    r = campaign("run", f, "--jobs", "2", "--out", out)
    assert r.returncode == 1, r.stderr
    assert "g0.6_p50MPa_r10 no_collapse" in r.stderr
    with xr.open_dataset(out / "cube.nc") as cube:
        cube = cube.squeeze("variant", drop=True)
        bad = cube.sel(standoff=0.6).squeeze()
        good = cube.sel(standoff=1.2).squeeze()
        assert bad["status"].item() == "no_collapse"
        assert "no collapse" in bad["status_message"].item()
        for name in SCALARS:
            assert np.isnan(bad[name].item()), name
            assert np.isfinite(good[name].item()), name
        assert good["status"].item() == "done"
        assert (cube["status_reference"].values == "done").all()
        assert cube.attrs["n_cases_done"] == 2
    state = json.loads((out / "state.json").read_text())
    statuses = {e["name"]: e["status"] for e in state["cases"].values()}
    assert statuses == {"nowall_p50MPa_r10": "done", "g0.6_p50MPa_r10": "no_collapse",
                        "g1.2_p50MPa_r10": "done"}
    case = next(c for c in load_campaign(f).cases if c.name == "g0.6_p50MPa_r10")
    assert check_case(case, out / "cases" / case.dirname).status == "no_collapse"
    assert check_case(case, out / "cases" / case.dirname).settled

    # the verdict is settled: a second run repeats nothing and still says exit 1 ...
    def runs() -> dict[str, int]:
        st = json.loads((out / "state.json").read_text())
        return {e["name"]: e["runs"] for e in st["cases"].values()}

    assert runs() == {"nowall_p50MPa_r10": 1, "g0.6_p50MPa_r10": 1, "g1.2_p50MPa_r10": 1}
    r = campaign("run", f, "--out", out)
    assert r.returncode == 1, r.stderr
    assert "1 settled" in r.stderr
    assert runs()["g0.6_p50MPa_r10"] == 1
    # ... and --retry runs it again (the same verdict), leaving the complete ones
    r = campaign("run", f, "--out", out, "--retry")
    assert r.returncode == 1, r.stderr
    assert runs() == {"nowall_p50MPa_r10": 1, "g0.6_p50MPa_r10": 2, "g1.2_p50MPa_r10": 1}


def signal_runner_when(f: Path, out: Path, pattern: str, sig: int, timeout: float
                       ) -> tuple[int, str]:
    """Start ``campaign run``, send ``sig`` once a file matching ``pattern`` exists
    under cases/.tmp; returns (exit code, stderr)."""
    proc = subprocess.Popen([*CAMPAIGN, "run", str(f), "--out", str(out)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            tmp = out / "cases" / ".tmp"
            if tmp.is_dir() and any(tmp.glob(pattern)):
                break
            time.sleep(0.05)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


@pytest.mark.slow
def test_sigterm_stops_cases_exit_4(tmp_path: Path) -> None:
    f = write_campaign(tmp_path / "term.toml", "term", "0.6")
    out = tmp_path / "term"
    rc, err = signal_runner_when(f, out, "*/run.log", signal.SIGTERM, 60)
    assert rc == 4, err
    assert "SIGTERM" in err
    assert processes_mentioning(str(out / "cases")) == []
    state = json.loads((out / "state.json").read_text())
    assert "interrupted" in {e["status"] for e in state["cases"].values()}


@pytest.mark.slow
def test_sigterm_keeps_the_checkpoint_and_the_rerun_resumes_it(tmp_path: Path) -> None:
    """A long case stopped at the end of a batch job is continued, not restarted, and
    ends exactly as an uninterrupted run (resume on the same ranks is bit for bit)."""
    extra = "[output]\nevery = 5\ncheckpoint_every = 20\n"
    f = write_campaign(tmp_path / "ck.toml", "ck", "0.6", extra)
    out = tmp_path / "ck"
    rc, err = signal_runner_when(f, out, "*/checkpoints/ckpt_*.h5", signal.SIGTERM, 120)
    assert rc == 4, err
    partial = list((out / "cases" / ".tmp").glob("*.partial"))
    assert len(partial) == 1 and list((partial[0] / "checkpoints").glob("ckpt_*.h5"))
    name = partial[0].name.removesuffix(".partial")
    r = campaign("run", f, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "resuming from the checkpoint" in r.stderr
    state = json.loads((out / "state.json").read_text())
    assert state["cases"][name]["runs"] == 2
    assert not any((out / "cases" / ".tmp").iterdir())
    fresh = tmp_path / "fresh"
    assert campaign("run", f, "--out", fresh).returncode == 0
    with xr.open_dataset(out / "cases" / name / "timeseries.nc") as a, \
            xr.open_dataset(fresh / "cases" / name / "timeseries.nc") as b:
        for var in ("void_area", "wall_probe_pressure", "kinetic_energy"):
            assert np.array_equal(a[var].values, b[var].values), var


@pytest.mark.slow
def test_sigkilled_runner_leaves_a_checkpoint_the_rerun_resumes(tmp_path: Path) -> None:
    """A runner killed outright (end of a batch job) cannot move its case aside: the
    next run finds the checkpointed directory and resumes it."""
    extra = "[output]\nevery = 5\ncheckpoint_every = 20\n"
    f = write_campaign(tmp_path / "k.toml", "k", "0.6", extra)
    out = tmp_path / "k"
    signal_runner_when(f, out, "*/checkpoints/ckpt_*.h5", signal.SIGKILL, 120)
    deadline = time.monotonic() + 20  # the watchdog stops the orphaned case
    while processes_mentioning(str(out / "cases")) and time.monotonic() < deadline:
        time.sleep(0.1)
    r = campaign("run", f, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "resuming from the checkpoint" in r.stderr
    assert not any((out / "cases" / ".tmp").iterdir())


@pytest.mark.slow
def test_snakemake_workflow_gives_the_same_cube(smoke_run: tuple[Path, float],
                                                 tmp_path: Path) -> None:
    if importlib.util.find_spec("snakemake") is None:
        pytest.skip("Snakemake is not installed (pip install -e '.[workflow]' installs it)")
    out = tmp_path / "smoke"
    r = subprocess.run([sys.executable, "-m", "snakemake", "-s", str(SNAKEFILE),
                        "-d", str(tmp_path), "--cores", "2", "--quiet", "--config",
                        f"campaign={SMOKE}", f"out={out}"],
                       capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    ours, _ = smoke_run
    timing = ["wall_seconds", "wall_seconds_reference", "core_seconds", "core_seconds_reference"]
    with xr.open_dataset(ours / "cube.nc") as a, xr.open_dataset(out / "cube.nc") as b:
        assert (b["status"].values == "done").all()
        assert a.attrs["campaign_toml"] == b.attrs["campaign_toml"]
        a = a.drop_vars(timing).drop_attrs(deep=False)
        b = b.drop_vars(timing).drop_attrs(deep=False)
        # bit-identical with a frozen source tree; the tolerance only absorbs round-off
        xr.testing.assert_allclose(a, b, rtol=1e-10, atol=0.0)
        for name, var in a.variables.items():
            assert var.attrs == b[name].attrs, name
            if var.dtype == object:
                assert (var.values == b[name].values).all(), name
    # the runner accepts the Snakemake case directories as complete
    camp = load_campaign(SMOKE)
    assert all(check_case(c, out / "cases" / c.dirname).ok for c in camp.cases)


def test_dry_run_into_a_closed_pipe_ends_without_a_traceback() -> None:
    """`sphmpi campaign run C --dry-run | head -0`: the reader is gone before the first
    line; the command stops quietly with exit 1, no traceback. (The reader leaves
    before anything is written, so the broken pipe is certain: a reader that takes a
    line first may find the whole listing already in the pipe's buffer.)"""
    proc = subprocess.Popen([sys.executable, "-m", "sphmpi.cli", "campaign", "run",
                             str(REPO / "campaigns" / "levels.toml"), "--dry-run"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 1
    assert "Traceback" not in err and "BrokenPipe" not in err


@pytest.mark.parametrize("path", sorted((REPO / "campaigns").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_every_shipped_campaign_parses(path: Path) -> None:
    """Each campaigns/*.toml expands into cases whose settings pass the configuration's
    rules (a file that a rule change broke fails here, not in a user's run)."""
    camp = load_campaign(path)
    assert camp.cases
    if path.stem == "axisymmetric_standoff":  # the spherical cavity's study
        assert all(c.config.axisymmetric for c in camp.cases)
        assert {c.config.sph.alpha for c in camp.cases} == {0.3}
