# Two entry points, both self-contained on a fresh machine with Python >= 3.11 and pip:
#   make demo   set up .venv and run the main job: a full campaign on the simulated rig
#   make test   set up .venv and the system packages the suite needs, and run the whole suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

# pip would compile every module it installs on one core, pymavlink's forty dialects among
# them (60 % of the install); they are compiled here on every core instead, except packages'
# tests and the dialects nothing loads (the ICD's MAVLink 2 common; mavutil's "all")
SKIP_PYC := pymavlink/dialects/(v10/(?!(all|__init__)\.py)|v20/(?!(common|all|__init__)\.py))|site-packages/.+/tests/

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[test]'
	$(BIN)/python -m compileall -q -j 0 -x '$(SKIP_PYC)' $(VENV)/lib
	touch $(STAMP)

# the package's own bytecode, for every process a run starts (the rig's, each command's):
# where bytecode is not written at import (PYTHONDONTWRITEBYTECODE), each would compile it
PACKAGES := analysis bench drivers icd protocols sim_hw benchmarks

demo: $(STAMP)
	$(BIN)/python -m compileall -q -j 0 $(PACKAGES)
	$(BIN)/bench demo --out out

# the suite's system packages first (Debian's chromium for the page's tests), then the suite
test: $(STAMP)
	bash tests/system-packages.sh
	$(BIN)/python -m compileall -q -j 0 $(PACKAGES)
	$(BIN)/python -m pytest -n 2 --dist loadfile

bench: $(STAMP)
	$(BIN)/python -m benchmarks.frf
	$(BIN)/python -m benchmarks.sim_rig
	$(BIN)/python -m benchmarks.drivers --check-s 60
	$(BIN)/python -m benchmarks.campaign
	$(BIN)/python -m benchmarks.pilot_display
	$(BIN)/python -m benchmarks.api
	$(BIN)/python -m benchmarks.prediction_coverage
	$(BIN)/python -m benchmarks.sweep

clean:
	rm -rf $(VENV) build *.egg-info
