# Two set-up commands (README): `make demo` and `make test`. Each creates .venv on first use and
# installs only what it uses: the demo the core package, the tests the test extras.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
# extras the test suite imports (pytest, hypothesis, evo; dask for the distributed sweep; gtsam
# for the isam2 reference; moviepy for RecordVideo). Add `rl` to run the PPO tests too (they
# skip without it): `make test TEST_EXTRAS=test,dist,gtsam,video,rl` (.ci/run does).
TEST_EXTRAS ?= test,dist,gtsam,video
# the rl extra's torch: the CPU build from PyTorch's own index (a 190 MB wheel; the extra about 1 GB
# installed with its dependencies), installed before the extra so that pip keeps it; a plain
# `pip install -e '.[rl]'` takes the registry's default torch with its CUDA wheels (several GB).
# Machines that cannot reach the index find torch 2.13.0+cpu on their disk (pip's find-links)
# after pip's retries; TORCH_INDEX= skips the index.
TORCH_CPU   := torch==2.13.0
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
PIP_TORCH_CPU = $(BIN)/pip install --quiet $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)) '$(TORCH_CPU)'

.PHONY: demo test venv rl bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.test-$(TEST_EXTRAS): pyproject.toml | $(BIN)/python
	$(if $(findstring rl,$(TEST_EXTRAS)),$(PIP_TORCH_CPU))
	$(BIN)/pip install --quiet -e '.[$(TEST_EXTRAS)]'
	touch $@

venv: $(VENV)/.core

# the opt-in rl extra (train, evaluate --policy, imitate, policy-study) with torch's CPU build
rl: $(VENV)/.rl

$(VENV)/.rl: pyproject.toml | $(BIN)/python
	$(PIP_TORCH_CPU)
	$(BIN)/pip install --quiet -e '.[rl]'
	touch $@

# the main job: closed-loop navigation on each estimator's estimate (about 1 minute on 2 cores)
demo: $(VENV)/.core
	$(BIN)/lmkf-gym compare --scenario closed_loop --runs 2 --speed 3 --out out/demo

test: $(VENV)/.test-$(TEST_EXTRAS)
	$(BIN)/python -m pytest -q

bench: $(VENV)/.core
	$(BIN)/lmkf-gym bench all

clean:
	rm -rf $(VENV) out
