# smampc — the two commands a user needs: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= results
JOBS   ?= 2

.PHONY: demo test lint bench plant clean venv docs

$(STAMP): pyproject.toml
	@# a venv without pip (python3-venv missing when it was made) is made again from scratch
	test -x $(BIN)/pip || { rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); } || \
	  { rm -rf $(VENV); echo "'$(PYTHON) -m venv' failed: on Debian/Ubuntu, apt-get install python3-venv"; exit 1; }
	@echo "== installing into $(VENV): pip, then smampc (editable) with its extras dev,"
	@echo "   robustness, data and rig and their dependencies (casadi, numpy, scipy, control, osqp, matplotlib,"
	@echo "   pytest, dask, tqdm, ...; a few minutes the first time)"
	$(BIN)/python -m pip install --progress-bar off --upgrade pip
	$(BIN)/python -m pip install --progress-bar off -e ".[dev,robustness,data,rig]"
	@$(BIN)/python -m pip list --format=freeze | grep -i -E '^(smampc|casadi|numpy|scipy|control|osqp|matplotlib)=' | sed 's/^/   installed: /'
	touch $(STAMP)

venv: $(STAMP)

## demo: the toolbox's main job (the paper's experiments on the simulated rig)
demo: $(STAMP)
	$(BIN)/smampc reproduce --out $(OUT)

## plant: the SMA wire demonstration (validation table and hysteresis plots)
plant: $(STAMP)
	$(BIN)/smampc plant --out $(OUT)/plant

## test: the whole suite (unit, property, closed-loop regression, C, notebooks via nbmake)
## (NOTEBOOKS= leaves the notebooks out: CI does, because `make docs` executes them next)
NOTEBOOKS ?= notebooks
test: $(STAMP)
	SMAMPC_NB_QUICK=$${SMAMPC_NB_QUICK:-1} $(BIN)/python -m pytest -n $(JOBS) --durations=15 $(if $(NOTEBOOKS),--nbmake $(NOTEBOOKS)) tests

## docs: the documentation site into docs/_build/html (warnings are errors; runs the notebooks)
DOCS_STAMP := $(VENV)/.installed-docs
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(BIN)/python -m sphinx -W --keep-going -b html docs docs/_build/html

lint: $(STAMP)
	$(BIN)/ruff check smampc tests benchmarks
	$(BIN)/mypy
	$(BIN)/python tools/check_size.py smampc

## bench: calibrated benchmarks (host, load, latency calibration, floors, ratios); one file
## with e.g. `make bench BENCH=benchmarks/bench_codegen.py`
BENCH ?= benchmarks/bench_codegen.py benchmarks/bench_adaptive.py $(filter-out \
	benchmarks/bench_codegen.py benchmarks/bench_adaptive.py,$(wildcard benchmarks/bench_*.py))
bench: $(STAMP)
	@for f in $(BENCH); do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache docs/_build docs/generated docs/gallery
