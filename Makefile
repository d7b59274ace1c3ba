# Both targets set everything up on a fresh machine: a Python 3.11 venv in .venv with the
# project installed, with the versions pinned in constraints.txt, then run.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml constraints.txt simulate/_cast.c
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -c constraints.txt -e ".[test]"
	@# The compiled helper is optional, and pip says nothing when it fails to build.
	@$(VENV)/bin/python -c "import simulate._cast" 2>/dev/null || echo "note: simulate/_cast.c did not \
	compile (no C compiler?): the simulator runs its numpy paths, with the same results, more slowly"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/lidarcap run --config configs/pipeline/demo.yaml

# Two pytest workers with one torch/OpenMP thread each: the two cores stay busy without
# threads waiting on each other. Whole files go to a worker (module fixtures built once), in
# the order tests/conftest.py sets (longest first), not xdist's most-tests-first.
test: $(STAMP)
	OMP_NUM_THREADS=1 $(VENV)/bin/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/body_bench.py

clean:
	rm -rf $(VENV) out runs .pytest_cache
