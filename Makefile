# Everything a fresh machine with Python 3.11 and make needs.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo table1 test test-all bench clean

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) on PATH (set PYTHON=...)"; exit 1; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# the ranges of pyproject.toml, pinned by constraints.txt: the same versions on every machine
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	# MAVProxy (a third MAVLink client for the tests) without its GUI/map dependencies (opencv, vtk)
	$(BIN)/python -m pip install --quiet --no-deps -c constraints.txt MAVProxy pyserial
	touch $(STAMP)

# The main job: the paper's flight experiment in SITL, proposed law and Alg 37, and their comparison.
demo: $(STAMP)
	$(BIN)/etasmc-sitl fly missions/paper_experiment.toml --speed max

table1: $(STAMP)
	$(BIN)/etasmc-sitl table1

# The default suite (slow end-to-end runs excluded; `make test-all` runs them too).
test: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" -n 2 --dist loadfile

test-all: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/table1.py
	$(BIN)/python benchmarks/plant.py --out benchmarks/results
	$(BIN)/python benchmarks/sim.py --out benchmarks/results
	$(BIN)/python benchmarks/fleet.py
	$(BIN)/python benchmarks/faults.py
	$(BIN)/python benchmarks/sweep.py

clean:
	rm -rf $(VENV) build *.egg-info
