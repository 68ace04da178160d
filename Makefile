# Every target bootstraps .venv from nothing, so a fresh clone needs only python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test test-fast lint demo demo-roc bench results clean fuzz thresholds

# The first target run on a fresh clone installs: pip says what it collects and installs, with
# its progress bars on a terminal (about a minute on 2 cores, most of it downloads).
$(STAMP): pyproject.toml avoid/detectors/_safa_kernel.c avoid/_scan_kernel.c
	@echo "== bootstrapping $(VENV): python3 -m venv, pip install -e '.[test]' (first run only)"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --disable-pip-version-check --progress-bar on -e '.[test]'
	touch $(STAMP)

# The SITL tier (tests/sitl: a real ArduCopter, ~4 min of flights that mostly wait on the
# autopilot) runs alongside the other tiers, its report printed after theirs; it skips with its
# reason when no SITL binary is beside the repository.
test: $(STAMP)
	@$(BIN)/python -m pytest tests/sitl > .sitl-tier.log 2>&1 & sitl=$$!; \
	$(BIN)/ruff check . && $(BIN)/ruff format --check .; lint=$$?; \
	$(BIN)/python -m pytest --ignore=tests/sitl; tiers=$$?; \
	wait $$sitl; flights=$$?; echo "== tests/sitl (run alongside)"; cat .sitl-tier.log; \
	test $$lint -eq 0 && test $$tiers -eq 0 && test $$flights -eq 0

# The lint and format check alone (`make test` runs them first).
lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

# The quick tiers, for the edit-test loop (under a minute here): unit, module and doctests,
# without the system tier (tests/system, tests/faults, tests/sitl: real processes, sockets,
# simulated flights, SITL) and without the tests over 2 s (marked slow). `make test` runs all.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow and not system" --ignore=tests/sitl

# The service as it flies, with no hardware: the simulated flight toward the shelves, the
# whole pipeline, OBSTACLE_DISTANCE to udpout:127.0.0.1:14550 (where a ground station
# listens), a live status line and a summary.
demo: $(STAMP)
	$(BIN)/avoid run --duration 15 --set zenoh.listen=

# The validated scene (dense-aisle: the regime that reproduces the paper's real ranking), one
# layout of 200 frames, labelled as the paper's labeller did; the service's default detector, the
# paper's and OS- and CHA-CFAR scored, the ROC plotted with the service's operating points.
# README says what it prints.
demo-roc: $(STAMP)
	$(BIN)/avoid sim dataset --scene dense-aisle --frames 200 --seed 1 --out demo/dense-aisle --force
	$(BIN)/avoid roc --dataset demo/dense-aisle --detector peaks:mode=mean \
	    --detector safa:D=9,train=10,guard=5 --detector os:k=0.7,train=10,guard=5 \
	    --detector cha:m=0.4 --json demo/dense-aisle-roc.json --plot demo/dense-aisle-roc.png --force
	@echo "ROC curves: demo/dense-aisle-roc.png, numbers: demo/dense-aisle-roc.json"

# >= 1,000,000 random and mutated byte streams through the TI packet framer (a few minutes):
# 1,000,000 inputs on one long stream, plus 30,000 hypothesis examples (with shrinking).
fuzz: $(STAMP)
	RADAR_AVOID_FUZZ_INPUTS=1000000 RADAR_AVOID_FUZZ_EXAMPLES=10000 \
	    $(BIN)/python -m pytest -q -p no:cacheprovider tests/unit/test_ti_fuzz.py

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

results: $(STAMP)
	$(BIN)/python docs/make_results.py --frames 500

clean:
	rm -rf $(VENV) demo build

# The calibrated thresholds of the detectors (avoid/detectors/thresholds.json), ~30 s; after a
# change to a detector's code or defaults (a test says when the table is stale).
# SPECS="a b" adds specs to the table.
thresholds: $(STAMP)
	$(BIN)/python -m radar_driver.sim.threshold_table $(if $(SPECS),--add $(SPECS))
