# Two entry points, each builds its own environment from the repo's files:
#   make demo   -- the main job on the bundled default
#   make test   -- the test suite (what .ci/run calls)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint clean

# the pip upgrade stays: the venv's own pip (23.2, ensurepip) installs the project too, but slower (fresh clone,
# 2026-12-25, load ~8: 70 s, against 3 s upgrade + 43 s install)
$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# compileall first: with PYTHONDONTWRITEBYTECODE set (as in this machine's environment) every process (the
# command, the dask fork server and workers; in the suite also its 2 xdist workers and CLI subprocesses) otherwise
# compiles fgcal's 45k lines again on every run; an installed wheel has its bytecode from pip (docs/speed.md 27)
demo: $(STAMP)
	$(BIN)/python -m compileall -q -j 0 fgcal
	$(BIN)/fgcal demo

test: $(STAMP)
	$(BIN)/ruff check fgcal tests tools examples benchmarks studies
	$(BIN)/python -m compileall -q -j 0 fgcal tests
	$(BIN)/python -m pytest -n auto --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check fgcal tests tools examples benchmarks studies

clean:
	rm -rf $(VENV) build *.egg-info
