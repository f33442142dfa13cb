# sphmpi: set-up, run, test, bench. Everything installs with pip into .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
RANKS  ?= 2
OUT    ?= out

.PHONY: setup run docs-config test test-fast bench validate clean campaign-smoke \
	campaign-resolution campaign-standoff campaign-highres campaign-levels \
	campaign-wall-convergence campaign-axisymmetric paper stability-maps \
	chart-stability bench-lammps chart-accuracy-speed

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# The default scene (gamma = 1.2, P_inf = 5 MPa, R0/dL = 40) on $(RANKS) MPI ranks,
# with the mpiexec that the mpich wheel put into the venv, then its picture
# $(OUT)/run.png (sphmpi plot; drawn for a run that went unstable too, and make still
# fails with the run's exit code). RUN_SNAPSHOT_EVERY: steps between particle snapshots,
# the picture's frames and what OVITO or ParaView open ($(OUT)/snapshots.pvd); 250 writes
# about 10 frames over the default scene's ~2100 steps (~8 MB each), and the run adds one
# at the collapse; 0 writes none.
RUN_SNAPSHOT_EVERY ?= 250
run: $(STAMP)
	$(BIN)/mpiexec -n $(RANKS) $(BIN)/sphmpi run --out $(OUT) \
		--set output.snapshot_every=$(RUN_SNAPSHOT_EVERY); rc=$$?; \
	if [ -f $(OUT)/summary.json ]; then $(BIN)/sphmpi plot $(OUT) || exit $$?; fi; \
	exit $$rc

# docs/configuration.md from the config metadata (sphmpi/config.py); tests check it is current.
docs-config: $(STAMP)
	$(BIN)/python -m sphmpi.docs_config

validate: $(STAMP)
	$(BIN)/sphmpi validate --resolution 20 --out $(OUT)/validate

# ruff first: a lint finding fails the target before the (long) test run
test: $(STAMP)
	$(BIN)/ruff check sphmpi tests benchmarks workflows
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

# Single-core throughput per kernel and resolution, 1 vs 2 ranks side by side, the
# flop/byte floor (fraction of the machine's rates reached), and sphmpi against LAMMPS
# when LAMMPS is installed (make bench-lammps installs it); then docs/performance.md from
# the tables (benchmarks/performance_page.py).
bench: $(STAMP)
	$(BIN)/python benchmarks/throughput.py --out benchmarks/results/throughput.md
	$(BIN)/python benchmarks/scaling.py --resolution 40 --out benchmarks/results/scaling.md
	$(BIN)/python benchmarks/floor.py --resolution 40 --out benchmarks/results/floor.md
	@if [ -x $(LAMMPS_VENV)/bin/lmp ]; then $(MAKE) --no-print-directory bench-lammps; \
	else echo "bench: LAMMPS is not installed, so no side-by-side table;" \
		"make bench-lammps installs it (pip, into $(LAMMPS_VENV)) and runs it"; fi
	$(BIN)/python benchmarks/performance_page.py --out docs/performance.md

# sphmpi against LAMMPS's SPH package, side by side. LAMMPS is not a dependency of
# sphmpi: it is installed from PyPI into its own environment, .lammps-venv.
LAMMPS_VENV := .lammps-venv
$(LAMMPS_VENV)/bin/lmp:
	$(PYTHON) -m venv $(LAMMPS_VENV)
	$(LAMMPS_VENV)/bin/python -m pip install --quiet lammps mpich

bench-lammps: $(STAMP) $(LAMMPS_VENV)/bin/lmp
	$(BIN)/python benchmarks/lammps_bench.py --lammps $(LAMMPS_VENV) \
		--out benchmarks/results/lammps.md

# Campaigns: one netCDF cube each, under $(OUT)/campaigns/<name>/cube.nc.
campaign-smoke: $(STAMP)
	$(BIN)/sphmpi campaign run campaigns/smoke.toml --jobs 2 --out $(OUT)/campaigns/smoke

campaign-resolution campaign-standoff campaign-highres campaign-levels: campaign-%: $(STAMP)
	$(BIN)/sphmpi campaign run campaigns/$*.toml --jobs 1 --out $(OUT)/campaigns/$*

# The spherical cavity (the axisymmetric scene) against gamma at 5 and 50 MPa, and its chart
# and table on the validation page (docs/figures/axisymmetric_standoff.png and .csv)
campaign-axisymmetric: $(STAMP)
	$(BIN)/sphmpi campaign run campaigns/axisymmetric_standoff.toml --jobs 1 \
		--out $(OUT)/campaigns/axisymmetric_standoff
	$(BIN)/sphmpi chart standoff $(OUT)/campaigns/axisymmetric_standoff/cube.nc \
		-o docs/figures/axisymmetric_standoff.png

# Grid convergence of the wall load (GCI on R0/dL 20 / 40 / 80, and 40 / 80 / 160 at gamma 1.2,
# 5 MPa; the R0/dL 160 cases take tens of minutes on 2 ranks), the same 40 / 80 / 160 triplet
# at a fixed artificial viscosity (its R0/dL 160 cases are copied, being the same runs), the
# chart and the results page.
campaign-wall-convergence: $(STAMP)
	$(BIN)/sphmpi campaign run campaigns/wall_convergence.toml --jobs 1 \
		--out $(OUT)/campaigns/wall_convergence
	mkdir -p $(OUT)/campaigns/wall_convergence_viscosity/cases
	cp -rn $(OUT)/campaigns/wall_convergence/cases/*_r160-* \
		$(OUT)/campaigns/wall_convergence_viscosity/cases/
	$(BIN)/sphmpi campaign run campaigns/wall_convergence_viscosity.toml --jobs 1 \
		--out $(OUT)/campaigns/wall_convergence_viscosity
	$(BIN)/sphmpi chart convergence $(OUT)/campaigns/wall_convergence/cube.nc \
		-o docs/figures/wall_convergence.png
	$(BIN)/python workflows/wall_convergence_report.py \
		$(OUT)/campaigns/wall_convergence/cube.nc -o docs/results_wall_convergence.md \
		--fixed-viscosity $(OUT)/campaigns/wall_convergence_viscosity/cube.nc

# The paper's figures (docs/results.md, docs/figures/): run the campaigns behind them, one
# case at a time (complete cases are skipped; exit code 1 = some case did not collapse, which
# the report shows, so it does not stop the target), then draw and check everything.
# The R0/dL = 133 Fig 6 campaigns (highres, then paper_fig6_highres_paper with the paper's
# settings) come last and are long (~5-30 min per case on this 2-core machine): they
# checkpoint every 300 s, so stopping make (SIGTERM, Ctrl-C) and
# running it again resumes the case in flight; PAPER_CAMPAIGNS="..." picks a subset.
PAPER_CAMPAIGNS ?= resolution standoff paper_fig5_outlines paper_fig4_standoff_r20 \
	paper_fig2_resolution_paper paper_fig4_standoff_paper paper_fig4_standoff_paper_r40 \
	highres paper_fig6_highres_paper
paper: $(STAMP)
	@for c in $(PAPER_CAMPAIGNS); do \
		$(BIN)/sphmpi campaign run campaigns/$$c.toml --jobs 1 --out $(OUT)/campaigns/$$c; \
		rc=$$?; if [ $$rc -gt 1 ]; then echo "campaign $$c: exit code $$rc" >&2; exit $$rc; fi; \
	done
	$(BIN)/python workflows/paper_report.py --campaigns $(OUT)/campaigns --docs docs

# Stability maps: the default method (mirror wall) over gamma x P_inf x R0/dL 20..200 with
# highres's R0/dL 133 cases, and the particle wall models at R0/dL 40 and 80; their pages
# docs/stability_map.md, docs/stability_map_walls.md and charts in docs/figures/. A campaign's
# exit code 1 (some case unstable: the verdict the map shows) does not stop the target.
STABILITY_CAMPAIGNS := stability_map highres stability_map_walls
stability-maps: $(STAMP)
	@for c in $(STABILITY_CAMPAIGNS); do \
		$(BIN)/sphmpi campaign run campaigns/$$c.toml --jobs 1 --out $(OUT)/campaigns/$$c; \
		rc=$$?; if [ $$rc -gt 1 ]; then echo "campaign $$c: exit code $$rc" >&2; exit $$rc; fi; \
	done
	$(BIN)/python workflows/stability_map_page.py $(OUT)/campaigns/stability_map \
		$(OUT)/campaigns/highres
	$(BIN)/python workflows/stability_map_page.py $(OUT)/campaigns/stability_map_walls \
		--png docs/figures/stability_map_walls.png --md docs/stability_map_walls.md

# Stability map (sphmpi study stability, ~10 min on one core): the study into
# $(OUT)/studies/stability, the chart beside it, a copy in docs/.
chart-stability: $(STAMP)
	$(BIN)/sphmpi study stability --jobs 1 --out $(OUT)/studies/stability
	$(BIN)/sphmpi chart stability $(OUT)/studies/stability/stability.nc \
		-o $(OUT)/studies/stability/stability_map.png
	mkdir -p docs
	cp $(OUT)/studies/stability/stability_map.png docs/stability.png

# Accuracy against speed (sphmpi study accuracy, campaigns/accuracy.toml: 15 method variants
# x R0/dL 10, 20, 40, ~25 min on one quiet core; complete cases are skipped on a re-run), the
# Pareto chart beside it (+ .csv/.nc), a copy in docs/.
chart-accuracy-speed: $(STAMP)
	$(BIN)/sphmpi study accuracy campaigns/accuracy.toml --jobs 1 --out $(OUT)/studies/accuracy
	$(BIN)/sphmpi chart pareto $(OUT)/studies/accuracy/accuracy.nc \
		-o $(OUT)/studies/accuracy/accuracy_speed.png
	cp $(OUT)/studies/accuracy/accuracy_speed.png docs/accuracy_speed.png

clean:
	rm -rf $(OUT) .pytest_cache
