# Two set-up commands (README): `make demo` and `make test`. Each creates .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test venv bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dist,video,rl,gtsam]'
	touch $(STAMP)

venv: $(STAMP)

# the main job: closed-loop navigation on each estimator's estimate (about 1 minute on 2 cores)
demo: $(STAMP)
	$(BIN)/lmkf-gym compare --scenario closed_loop --runs 2 --speed 3 --at-waypoint 5 --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/lmkf-gym bench all

clean:
	rm -rf $(VENV) out
