# The two commands of a fresh machine:
#   make run    sets up .venv (when missing) and runs the main job
#   make test   sets up .venv (when missing) and runs ruff and the tests
#   make test-slow  the tests marked slow (CI runs both: .ci/run)
# EXTRAS picks the optional dependencies (default test; CI: test,cluster).
# errorlab is installed into a virtual environment, so this works where the system
# Python refuses `pip install` (PEP 668, as on Debian). Where Python's venv module is
# missing (Debian without python3-venv) and we are root with apt-get, it is installed
# first; otherwise the command says what to install.
PYTHON ?= python3
VENV ?= .venv
EXTRAS ?= test
BIN := $(VENV)/bin
comma := ,
STAMP := $(VENV)/.installed-$(subst $(comma),-,$(EXTRAS))

.PHONY: run test test-slow setup bench-gpu

setup: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c "import ensurepip, venv" 2>/dev/null || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv; \
	  else \
	    echo "make: Python's venv module is missing: install python3-venv (Debian, Ubuntu) and run make again" >&2; \
	    exit 1; \
	  fi; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	@# pip byte-compiles what it installs, but not an editable install's own sources:
	@# where PYTHONDONTWRITEBYTECODE is set (as in many containers) every command would
	@# compile errorlab's modules again (0.1-0.3 s of each run's start-up)
	$(BIN)/python -m compileall -q errorlab
	@touch $@

run: setup
	$(BIN)/errorlab run studies/paper_validation.toml --out out/paper_validation

test: setup
	$(BIN)/ruff check errorlab tests
	$(BIN)/python -m pytest

test-slow: setup
	$(BIN)/python -m pytest -m slow

# The bench on a machine with a CUDA GPU whose Python already holds JAX with CUDA
# (jax[cuda12], or jax with jax-cuda13-plugin) and errorlab's dependencies, which may
# reach no package index: no .venv, errorlab from this folder. The card's name, then the
# bench's JSON (samples/s with 2^22 rows per call; BENCH_ARGS adds or overrides options,
# e.g. --chunk-size 8388608). No compilation cache, study or image timing: a GPU is lent
# for minutes.
BENCH_ARGS ?=
bench-gpu:
	nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
	PYTHONPATH=$(CURDIR) $(PYTHON) -m errorlab.cli bench --json --no-cache --no-study \
	  --no-image --loop-samples 200 $(BENCH_ARGS)
