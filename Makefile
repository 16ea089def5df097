# smcog: `make run` designs a common gripper (default: the built-in example family);
# `make test` runs the test suite. Both set up the virtual environment on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
EXAMPLE := examples/plates
PARTS  ?= $(EXAMPLE)
CONFIG ?= configs/default.toml
OUT    ?= runs/$(notdir $(abspath $(PARTS)))
ARGS   ?=

RUN    ?= runs/plates
ROOT   ?=

.PHONY: run test bench venv example clean sql nightly browser solver docs

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -r requirements.txt
	touch $@

example: venv
	@test -d $(EXAMPLE) || $(PY) -m pipeline example $(EXAMPLE)

run: venv solver
	@if [ "$(PARTS)" = "$(EXAMPLE)" ]; then $(MAKE) --no-print-directory example; fi
	$(PY) -m pipeline run "$(PARTS)" --config "$(CONFIG)" --out "$(OUT)" $(ARGS)

# the report test opens the HTML in Debian's chromium; installed here where apt-get can
browser:
	@command -v chromium >/dev/null 2>&1 || { (apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
	  apt-get install -y -qq chromium) >/dev/null 2>&1 || echo "note: chromium not installed; the browser test will skip"; }

# the shell sag runs CalculiX (Debian's calculix-ccx); installed here where apt-get can
solver:
	@command -v ccx >/dev/null 2>&1 || { (apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
	  apt-get install -y -qq calculix-ccx) >/dev/null 2>&1 || echo "note: calculix-ccx not installed; the sag falls back to the plate and the shell tests skip"; }

# one pytest-xdist worker per core; a test file runs whole on one worker, so its module fixtures run
# once, the longest files first (tests/conftest.py, LONGEST_FIRST); then the Ray tests alone (marker
# ray): their cluster's two nodes share the cores, and beside the other worker they took 5.5 min, alone 2
test: venv browser solver
	$(PY) -m pytest -q -n auto --dist loadfile --no-loadscope-reorder -m "not ray" tests
	$(PY) -m pytest -q -m ray tests

nightly: venv
	@test -n "$(ROOT)" || { echo "usage: make nightly ROOT=folder-of-families [OUT=runs/nightly]"; exit 2; }
	$(PY) -m pipeline nightly "$(ROOT)" $(if $(filter command line,$(origin OUT)),--out "$(OUT)") $(ARGS)

sql: venv
	@$(PY) -m pipeline sql "$(RUN)"

bench: venv
	$(PY) bench/bench_doors4.py

# docs/config.md is generated from the config schema (tests/test_config.py checks it is current)
docs: venv
	$(PY) -m pipeline.core.config > docs/config.md

clean:
	rm -rf runs examples .cache build *.egg-info
