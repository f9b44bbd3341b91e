# Set-up is two commands on a fresh machine: `make demo` and `make test`.
# TORCH_SPEC is installed before the package so that pip does not pull a CUDA build;
# override it elsewhere, e.g. `make demo TORCH_SPEC="torch==2.13.0 --index-url ..."`.
PYTHON ?= python3.11
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo demo-policy test install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet $(TORCH_SPEC)
	$(BIN)/python -m pip install --quiet -e ".[test,ray,lerobot]"
	touch $(STAMP)

install: $(STAMP)

# The whole pipeline at small scale on Lift (~3 min on 2 cores once installed; README). Every step resumes, so an
# interrupted demo continues where it stopped (--resume only where a training state exists: it is an error on
# a fresh folder). The policy is the shipped artifacts/lift_policy
# (POLICY=... to use your own; `make demo-policy` trains one here, ~40 min).
# benchmarks/demo.yaml reads its forecaster from DEMO, so it is fixed
DEMO := runs/demo
POLICY ?= artifacts/lift_policy
demo: $(STAMP)
	$(BIN)/sahorizon collect --task lift --episodes 60 --out $(DEMO)/lift.hdf5 --seed 0 --workers 2
	$(BIN)/sahorizon train scores --data $(DEMO)/lift.hdf5 --out $(DEMO)/scores --steps 1500 --hidden 256 \
		--depth 3 --batch-size 256 $(if $(wildcard $(DEMO)/scores/state),--resume,)
	$(BIN)/sahorizon attention label --data $(DEMO)/lift.hdf5 --scores $(DEMO)/scores
	$(BIN)/sahorizon attention plot --data $(DEMO)/lift.hdf5 --demo 0
	$(BIN)/sahorizon train forecaster --data $(DEMO)/lift.hdf5 --out $(DEMO)/forecaster --steps 1000 \
		$(if $(wildcard $(DEMO)/forecaster/state),--resume,)
	$(BIN)/sahorizon benchmark --config benchmarks/demo.yaml

demo-policy: $(STAMP)
	$(BIN)/sahorizon collect --task lift --episodes 200 --out data/lift.hdf5 --seed 0 --workers 2
	$(BIN)/sahorizon train policy --data data/lift.hdf5 --out runs/lift_ddim_lr5e-4_s0 --seed 0 --eval-every 500 $(if $(wildcard runs/lift_ddim_lr5e-4_s0/config.json),--resume,)

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
