# Two commands matter on a fresh clone: `make serve` and `make test`.
# Both create the virtualenv if it is missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install test lint bench-model clean serve openapi

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# The local CPU wheel first, so nothing later can pull a CUDA build of torch.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev,plot]'
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest

bench-model: $(STAMP)
	$(BIN)/python -m curve_core.lab.bench.model_latency

# Serves CURVE_CHECKPOINT (default weights/curve-v1) on CURVE_HOST:CURVE_PORT
# (default 127.0.0.1:8000) with the in-process session store; every CURVE_* variable applies.
serve: $(STAMP)
	$(BIN)/curve serve

# Regenerates openapi.yaml from the app (a test checks that it matches what the app serves).
openapi: $(STAMP)
	$(BIN)/python -m service.openapi openapi.yaml

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
