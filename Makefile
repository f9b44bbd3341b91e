# Set-up is two commands on a fresh machine: `make demo` and `make test`.
# TORCH_SPEC is installed before the package so that pip does not pull a CUDA build;
# override it elsewhere, e.g. `make demo TORCH_SPEC="torch==2.13.0 --index-url ..."`.
PYTHON ?= python3.11
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH_SPEC)
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/sahorizon collect --task lift --episodes 4 --out runs/demo/lift.hdf5 --seed 0
	$(BIN)/sahorizon inspect runs/demo/lift.hdf5

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
