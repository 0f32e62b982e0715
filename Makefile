# cobra-casadi: every target creates .venv/ and installs what it needs on first use.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell sha256sum pyproject.toml | cut -c1-12)
OUT ?= out

.PHONY: all derive validate lint test test-fast bench results mpc robustness-pybullet identify sweep-demo \
	validity example clean

all: validate

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-*
	touch $@

## derive: SymPy derivation -> generated/ (C, manifest, compiled library); no-op when up to date
derive: $(STAMP)
	$(PY) -m cobra_derivation

## validate: the paper's comparison (cascade model vs the PyBullet discrete ring) -> $(OUT)/validate
validate: derive
	$(PY) -m cobra_casadi validate --out $(OUT)/validate

## lint: ruff (lint and format check, lines within 100 characters)
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

## test: the whole test suite (slow tests included), one worker per core (pytest-xdist); lists
## the 15 slowest tests, to keep it under ~10 min
test: derive
	$(PY) -m pytest -q -n auto --dist worksteal --durations=15

## test-fast: everything but the tests marked slow
test-fast: derive
	$(PY) -m pytest -q -n auto --dist worksteal -m "not slow"

## bench: speed figures against the baselines the issues name (installs do-mpc for the comparison)
## -> $(OUT)/bench/BENCH.txt as well
bench: derive
	$(PY) -m pip install -q -e '.[test,bench]'
	mkdir -p $(OUT)/bench
	set -o pipefail; $(PY) -m benchmarks | tee $(OUT)/bench/.BENCH.txt
	mv $(OUT)/bench/.BENCH.txt $(OUT)/bench/BENCH.txt

## results: docs/results/{validate,mpc,bench}.md regenerated from the three reports (~1.5 h on 2 cores)
results: validate mpc bench
	$(PY) -m cobra_casadi results --runs $(OUT)

## mpc: closed-loop heading-control demos on both plants -> $(OUT)/mpc/REPORT.md
mpc: derive
	$(PY) -m cobra_casadi demo --out $(OUT)/mpc

## robustness-pybullet: make mpc's robustness table on the PyBullet ring (24 closed loops,
## ~4 min each) -> $(OUT)/robustness-pybullet/REPORT.md
robustness-pybullet: derive
	$(PY) -m cobra_casadi demo --plants '' --references '' --unreachable '' --no-reach \
		--robustness-engine pybullet --out $(OUT)/robustness-pybullet

## identify: the patch term per slope, 84 twin runs + 16 closed loops -> generated/ring_patch.json
identify: derive
	$(PY) -m cobra_casadi identify

## sweep-demo: impulse timing x amplitude map -> $(OUT)/sweep
sweep-demo: derive
	rm -rf $(OUT)/sweep && $(PY) -m cobra_casadi sweep sweeps/impulse_timing_amplitude.toml --out $(OUT)/sweep

## validity: where the cascade model agrees with the twin ring, b0 x amplitude -> $(OUT)/validity
validity: derive
	rm -rf $(OUT)/validity && $(PY) -m cobra_casadi sweep sweeps/validity_b0_amplitude.toml --out $(OUT)/validity

## example: the worked example (examples/worked_example.py) -> $(OUT)/example
example: derive
	$(PY) examples/worked_example.py --out $(OUT)/example

clean:
	rm -rf $(OUT) generated/lib*.so generated/.build-* generated/.lock
