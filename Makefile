# The two set-up commands of the README: `make demo` and `make test`.
# Each creates .venv on first use (only the package registries are needed).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench docs clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev,sim,plot,docs]"
	touch $(STAMP)

# The library's matrices are small (7x7 to 15x22); on 2 shared cores a multi-threaded BLAS spends more
# time synchronizing than computing (bench/learning.py: 3.8 s single-threaded vs 9.9 s), and the demo
# runs its simulations in worker processes. So the demo, the tests and the benchmarks use one BLAS thread each.
BLAS1 := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

demo: $(STAMP)
	$(BLAS1) $(PY) -m skillseq demo

test: $(STAMP)
	$(BLAS1) $(PY) -m pytest -q

bench: $(STAMP)
	for b in bench/learning.py bench/branches.py bench/planning.py bench/sequencing.py bench/sim.py; do $(BLAS1) $(PY) $$b || exit 1; done

# The API reference (HTML, from the docstrings, pdoc) in build/api; fails on any warning.
docs: $(STAMP)
	$(BLAS1) $(PY) docs/build_api.py --out build/api

clean:
	rm -rf $(VENV) build src/*.egg-info
