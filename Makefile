# Two entry points, each builds its own environment from the repo's files:
#   make demo   -- the main job on the bundled default
#   make test   -- the test suite (what .ci/run calls)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/fgcal demo

test: $(STAMP)
	$(BIN)/ruff check fgcal tests tools examples benchmarks studies
	$(BIN)/python -m pytest -n auto --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check fgcal tests tools examples benchmarks studies

clean:
	rm -rf $(VENV) build *.egg-info
