# Two commands matter on a fresh clone: `make serve` and `make test`.
# Both create the virtualenv if it is missing and install from the lock files in requirements/.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# The supported Python (the lock files are resolved for it; `make test` checks it).
SUPPORTED_PYTHON := 3.11
# torch is locked to its CPU build (torch==2.13.0+cpu). pip's configured sources have it here;
# elsewhere point this at PyTorch's CPU wheel index, e.g.
#   make serve TORCH_INDEX=https://download.pytorch.org/whl/cpu
TORCH_INDEX ?=
PIP := $(BIN)/python -m pip install --quiet $(if $(TORCH_INDEX),--extra-index-url $(TORCH_INDEX))

.PHONY: serve test test-fast lint check-python install install-serve bench bench-scale bench-model soak openapi docs lock clean

$(BIN)/python:
	@$(PYTHON) -c 'import sys; v = "%d.%d" % sys.version_info[:2]; sys.exit(None if v == "$(SUPPORTED_PYTHON)" else "Python $(SUPPORTED_PYTHON) is required; $(PYTHON) is " + v)'
	$(PYTHON) -m venv $(VENV)

# Serving: the core, the serve extra and the client extra (httpx: `curve replay`, `curve_client`),
# so every example of the README runs on this install alone.
$(VENV)/.serve: requirements/serve.lock pyproject.toml | $(BIN)/python
	$(PIP) -r requirements/serve.lock
	$(PIP) --no-deps -e .
	touch $@

# Everything: every extra plus the dev tools (a superset of the serve install).
$(VENV)/.dev: requirements/dev.lock pyproject.toml | $(BIN)/python
	$(PIP) -r requirements/dev.lock
	$(PIP) --no-deps -e .
	touch $@ $(VENV)/.serve

install-serve: $(VENV)/.serve
install: $(VENV)/.dev

# Serves CURVE_CHECKPOINT (default weights/curve-v3) on CURVE_HOST:CURVE_PORT
# (default 127.0.0.1:8000) with the in-process session store; every CURVE_* variable applies.
serve: $(VENV)/.serve
	$(BIN)/curve serve

check-python: $(VENV)/.dev
	@$(BIN)/python -c 'import sys; v = "%d.%d" % sys.version_info[:2]; sys.exit(None if v == "$(SUPPORTED_PYTHON)" else "the virtualenv runs Python " + v + ", not $(SUPPORTED_PYTHON): make clean")'

lint: $(VENV)/.dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

# pytest exits 5 when it collects no test, which fails this target like any other failure.
test: check-python lint
	$(BIN)/python -m pytest

# The inner loop: every test but those marked slow (live servers, Redis, Prometheus, the shipped
# model's suites); `make test` still runs them all.
test-fast: check-python lint
	$(BIN)/python -m pytest -m "not slow"

# Echo ceiling, the service with and without batching, the naive baseline, model work and the
# memory of 10,000 sessions, in one run; rewrites the figures in BENCHMARKS.md (about 5 minutes).
# BASELINE="<commit> ..." adds each commit's service (its code and checkpoint) as a before row.
bench: $(VENV)/.dev
	$(BIN)/python -m curve_client.benchmark $(if $(BASELINE),--baseline $(BASELINE)) \
		--out BENCHMARKS.md --json .bench.json

# Two workers vs one over a real Redis (loopback, free port, stopped by PID; apt-get installs it if
# missing), and a local six-node Redis Cluster: Redis's round trips, CPU and memory per frame and
# session, and the capacity model for 10,000 vehicles at 10 frames/s; rewrites the scale section
# of BENCHMARKS.md (about 9 minutes). BASELINE=<commit> adds that commit's store as the before.
bench-scale: $(VENV)/.dev
	$(BIN)/python -m curve_client.scaling_bench --cluster $(if $(BASELINE),--baseline $(BASELINE)) \
		--out BENCHMARKS.md --json .bench-scale.json

bench-model: $(VENV)/.dev
	$(BIN)/curve bench model-latency

# Soak: `curve serve` on a free loopback port (started, and stopped by PID, by the script) under
# open-loop load at half its measured saturating rate (or SOAK_RATE frames/s) for SOAK_SECONDS
# after a 30 s warm-up; prints errors, latency and the server's RSS, and fails on any error or an
# RSS growth of 5 % or more. The CI form: make soak SOAK_SECONDS=60.
SOAK_SECONDS ?= 600
SOAK_RATE ?=
soak: $(VENV)/.dev
	$(BIN)/python -m curve_client.soak --seconds $(SOAK_SECONDS) $(if $(SOAK_RATE),--rate $(SOAK_RATE))

# Regenerates openapi.yaml from the app (a test checks that it matches what the app serves).
openapi: $(VENV)/.dev
	$(BIN)/curve openapi openapi.yaml

# Regenerates the settings table of docs/service.md from service.settings.Settings (a test checks it).
docs: $(VENV)/.dev
	$(BIN)/python -m service.settings_doc docs/service.md

# Re-resolves requirements/*.lock in fresh virtualenvs (needs the package registries).
lock:
	PYTHON=$(PYTHON) TORCH_INDEX=$(TORCH_INDEX) sh requirements/lock.sh

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .import_linter_cache .bench.json
