# ilstd: the two commands of the README, plus a few helpers.
#
#   make demo    create .venv if missing, install ilstd, draw the figures into out/
#   make test    the whole test suite (slow tests included), as CI runs it
#   make test-fast  the tests not marked slow (a few minutes)
#   make bench   the distribution benchmark (rewrites its section of benchmarks/RESULTS.md)
#   make docs    the documentation (Sphinx, warnings are errors) into out/docs
#
# Dr.Jit's LLVM backend needs a system libLLVM >= 16 (Debian bookworm's LLVM 15
# aborts on float min/max).  DRJIT_LIBLLVM_PATH is taken from the environment if
# set, otherwise found by .ci/find-libllvm; on Debian/Ubuntu `apt-get install
# libllvm19` provides one.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.ilstd-installed
EXTRAS ?= dev
DEMO_ARGS ?=
PYTEST_ARGS ?=

DRJIT_LIBLLVM_PATH ?= $(shell .ci/find-libllvm)
export DRJIT_LIBLLVM_PATH
export MPLBACKEND ?= Agg

.PHONY: demo test test-fast bench docs venv check-llvm clean

demo: venv check-llvm
	$(PY) examples/demo.py $(DEMO_ARGS)

test: venv check-llvm
	$(PY) -m pytest -q $(PYTEST_ARGS) tests

test-fast: venv check-llvm
	$(PY) -m pytest -q -m "not slow" $(PYTEST_ARGS) tests

bench: venv check-llvm
	$(PY) benchmarks/bench_distributions.py --write benchmarks/RESULTS.md

docs: venv check-llvm
	$(PY) -m sphinx -W --keep-going -b html docs out/docs
	@echo "documentation: out/docs/index.html"

venv: $(STAMP)

# Create the venv if it is missing; install the package (editable) with its extras
# when the stamp is missing and the venv lacks them, or when pyproject.toml changed.
$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@if [ -e $(STAMP) ] || ! $(PY) -c "import ilstd, drjit, mitsuba, pytest, scipy, matplotlib, tqdm, sphinx, myst_parser, mypy, dask, distributed" 2>/dev/null; then \
	    echo "installing ilstd[$(EXTRAS)] into $(VENV)"; \
	    $(PY) -m pip install --upgrade pip && $(PY) -m pip install -e ".[$(EXTRAS)]"; \
	fi
	@touch $(STAMP)

check-llvm:
	@if [ -z "$(DRJIT_LIBLLVM_PATH)" ]; then \
	    echo "warning: no libLLVM >= 16 found; Dr.Jit's llvm variants need one (Debian: apt-get install libllvm19)" >&2; \
	else echo "DRJIT_LIBLLVM_PATH=$(DRJIT_LIBLLVM_PATH)"; fi

clean:
	rm -rf out .pytest_cache
