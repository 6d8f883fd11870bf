# Two set-up commands (README): `make demo` and `make test`. Each creates .venv on first use and
# installs only what it uses: the demo the core package, the tests the test extras.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
# extras the test suite imports (pytest, hypothesis, evo; dask for the distributed sweep; gtsam
# for the isam2 reference; moviepy for RecordVideo). Add `rl` to run the PPO tests too (they
# skip without it): `make test TEST_EXTRAS=test,dist,gtsam,video,rl` (.ci/run does).
TEST_EXTRAS ?= test,dist,gtsam,video
# the rl extra's torch: 2.13.0 is the CPU build these machines hold on disk; a plain range would
# pull several GB of CUDA wheels from the registry
TORCH_CPU := torch==2.13.0

.PHONY: demo test venv bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.test-$(TEST_EXTRAS): pyproject.toml | $(BIN)/python
	$(if $(findstring rl,$(TEST_EXTRAS)),$(BIN)/pip install --quiet '$(TORCH_CPU)')
	$(BIN)/pip install --quiet -e '.[$(TEST_EXTRAS)]'
	touch $@

venv: $(VENV)/.core

# the main job: closed-loop navigation on each estimator's estimate (about 1 minute on 2 cores)
demo: $(VENV)/.core
	$(BIN)/lmkf-gym compare --scenario closed_loop --runs 2 --speed 3 --at-waypoint 5 --out out/demo

test: $(VENV)/.test-$(TEST_EXTRAS)
	$(BIN)/python -m pytest -q

bench: $(VENV)/.core
	$(BIN)/lmkf-gym bench all

clean:
	rm -rf $(VENV) out
