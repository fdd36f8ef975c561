# The README's two commands are `make demo` and `make test`; each runs the set-up first.
# FSI_VENV (honoured by scripts/setup.sh too) or VENV=... picks the venv; .venv by default.
VENV ?= $(or $(FSI_VENV),.venv)
PY := $(VENV)/bin/python
MPIRUN := OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 mpirun
OUT ?= results

.PHONY: setup demo test test-serial test-mpi test-full test-trixie bench clean
setup:
	@FSI_VENV=$(VENV) bash scripts/setup.sh

demo: setup
	$(VENV)/bin/fsi study collagen -o $(OUT)/collagen

test: test-serial test-mpi

# Each needs the set-up (also under make -j, where prerequisites run side by side).
test-serial: setup
	$(PY) -m pytest -q --color=no tests

# The MPI tests again on two real ranks (each rank runs pytest; rank 0 reports).
test-mpi: setup
	$(MPIRUN) -n 2 $(PY) -m pytest -q --color=no -m "mpi and not slow" -p no:cacheprovider tests

test-full: setup
	$(PY) -m pytest -q -m "" tests
	$(MPIRUN) -n 2 $(PY) -m pytest -q -m "mpi" -p no:cacheprovider tests

# Developer convenience (root; CI does not run it): `make test` in a Debian 13 / dolfinx 0.9 root.
TRIXIE ?= /work/trixie
test-trixie:
	bash scripts/trixie.sh $(TRIXIE) make test

bench: setup
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b; done

clean:
	rm -rf $(OUT) .pytest_cache
