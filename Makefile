# Two commands for a fresh clone:  make demo   and   make test
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

# Submit the quickstart grid, run workers until the queue is empty, redraw the figures.
demo: $(STAMP)
	$(PY) -m jobs.submit grids/smoke/quickstart.yaml
	$(PY) -m jobs.worker --workers 2 --until-empty
	$(PY) -m jobs.status --grid quickstart
	$(PY) -m analysis.figures --grid quickstart --out figures/quickstart
	@cat figures/quickstart/summary.md

test: $(STAMP)
	$(PY) -m pytest -q --durations=20 -n auto --dist loadfile

bench: $(STAMP)
	$(PY) bench/queue.py
	$(PY) bench/basis.py
	$(PY) bench/train_step.py

clean:
	rm -rf $(VENV) runs figures results.db results.db-wal results.db-shm
