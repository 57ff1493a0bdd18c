# smampc — the two commands a user needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= results
JOBS   ?= 2

.PHONY: demo test lint bench plant clean venv

$(STAMP): pyproject.toml
	@# a venv without pip (python3-venv missing when it was made) is made again from scratch
	test -x $(BIN)/pip || { rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); } || \
	  { rm -rf $(VENV); echo "'$(PYTHON) -m venv' failed: on Debian/Ubuntu, apt-get install python3-venv"; exit 1; }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,robustness,rig]"
	touch $(STAMP)

venv: $(STAMP)

## demo: the toolbox's main job (the paper's experiments on the simulated rig)
demo: $(STAMP)
	$(BIN)/smampc reproduce --out $(OUT)

## plant: the SMA wire demonstration (validation table and hysteresis plots)
plant: $(STAMP)
	$(BIN)/smampc plant --out $(OUT)/plant

## test: the whole suite (unit, property, closed-loop regression, C, notebooks via nbmake)
test: $(STAMP)
	$(BIN)/python -m pytest -n $(JOBS) --nbmake tests notebooks

lint: $(STAMP)
	$(BIN)/ruff check smampc tests benchmarks
	$(BIN)/mypy

bench: $(STAMP)
	@for f in benchmarks/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
