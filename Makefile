# One-command entry points: `make demo`, `make test`. Override the interpreter with PYTHON=/path.

VENV := .venv
# Editable installs, in install order; extras in brackets. Add a folder here to install one more.
DISTRIBUTIONS := .[test] envs policies[analysis]
PYPROJECTS := $(foreach d,$(DISTRIBUTIONS),$(firstword $(subst [, ,$(d)))/pyproject.toml)
STAMP := $(VENV)/.installed
RUN_ENV := MUJOCO_GL=egl HF_HUB_OFFLINE=1
# lerobot-train's environment, lerobot_fls/constants.py's TRAINING_ENV (one torch thread; large tensors' memory
# kept between updates): read from the installed package when a recipe runs
TRAIN_ENV = $(or $(shell $(VENV)/bin/python -c 'from lerobot_fls.constants import TRAINING_ENV as e; print(*(f"{k}={v}" for k, v in e.items()))'),\
  $(error could not read TRAINING_ENV from lerobot_fls.constants with $(VENV)/bin/python: run make setup))

# The first candidate that actually runs as Python 3.12 (a pyenv shim may exist and still fail).
is_python312 = $(if $(1),$(shell $(1) -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' >/dev/null 2>&1 && echo $(1)))
PYTHON_CANDIDATES = python3.12 $(sort $(wildcard $(HOME)/.pyenv/versions/3.12*/bin/python3.12))
PYTHON ?= $(firstword $(foreach p,$(PYTHON_CANDIDATES),$(call is_python312,$(p))))

.PHONY: setup test demo rnnpb paper bench clean

setup: $(STAMP)

$(VENV)/bin/python:
	@if [ -z "$(PYTHON)" ]; then \
	  echo "error: Python 3.12 is required and none was found (tried: $(PYTHON_CANDIDATES))." >&2; \
	  echo "       Pass one explicitly: make $(MAKECMDGOALS) PYTHON=/path/to/python3.12" >&2; exit 1; fi
	@if [ -z "$(call is_python312,$(PYTHON))" ]; then \
	  echo "error: PYTHON=$(PYTHON) does not run as Python 3.12, which is required." >&2; \
	  echo "       Pass one explicitly: make $(MAKECMDGOALS) PYTHON=/path/to/python3.12" >&2; exit 1; fi
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(VENV)/bin/python $(PYPROJECTS)
	$(VENV)/bin/python -m pip install --upgrade pip
	$(VENV)/bin/python -m pip install $(foreach d,$(DISTRIBUTIONS),-e '$(d)')
	touch $@

# The lint, the format check, the type check (its files and options: [tool.mypy] in pyproject.toml), the tests.
test: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(RUN_ENV) $(VENV)/bin/python -m pytest -q

demo: setup
	$(RUN_ENV) $(VENV)/bin/fls demo --out outputs/demo

# The imitation experiment on the demo's constrained dataset (run `make demo` first): RNNPB trained by
# lerobot-train on CPU, then `fls evaluate` on every source peg. About 25 min on 2 cores.
RNNPB_DATA := outputs/demo/datasets/constrained
RNNPB_OUT := outputs/rnnpb
RNNPB_STEPS ?= 2200
rnnpb: setup
	@test -d $(RNNPB_DATA) || { echo "error: $(RNNPB_DATA) is missing: run make demo first" >&2; exit 1; }
	rm -rf $(RNNPB_OUT)
	$(TRAIN_ENV) $(RUN_ENV) $(VENV)/bin/lerobot-train --policy.type=rnnpb --dataset.repo_id=local/fls \
	  --dataset.root=$(RNNPB_DATA) --dataset.video_backend=pyav --policy.device=cpu --policy.push_to_hub=false \
	  --policy.sequence_length=330 --batch_size=8 --num_workers=2 --seed=0 --steps=$(RNNPB_STEPS) --save_freq=200 \
	  --wandb.enable=false --output_dir=$(RNNPB_OUT)/train
	$(RUN_ENV) $(VENV)/bin/fls evaluate --policy-path $(RNNPB_OUT)/train/checkpoints/last/pretrained_model \
	  --out $(RNNPB_OUT)/eval

# The paper's experiment (results/paper/experiment.toml): every cell without a committed result file is
# trained by lerobot-train and evaluated by lerobot-eval (hours on 2 cores; interrupted cells resume),
# then the depth-error sweep and the constraint-shield evaluation, each skipping what has a result, then
# the tables and figures are rebuilt from the result files.
PAPER_SPEC := results/paper/experiment.toml
paper: setup
	$(RUN_ENV) $(VENV)/bin/fls experiment run --spec $(PAPER_SPEC)
	$(RUN_ENV) $(VENV)/bin/fls experiment sweep --spec $(PAPER_SPEC)
	$(RUN_ENV) $(VENV)/bin/fls experiment shield --spec $(PAPER_SPEC)
	$(RUN_ENV) $(VENV)/bin/fls experiment report --spec $(PAPER_SPEC)

bench: setup
	$(RUN_ENV) $(VENV)/bin/python benchmarks/env_throughput.py
	$(RUN_ENV) $(VENV)/bin/python benchmarks/collection_time.py
	$(RUN_ENV) $(VENV)/bin/python benchmarks/demo_time.py
	$(TRAIN_ENV) $(RUN_ENV) $(VENV)/bin/python benchmarks/policy_latency.py
	$(RUN_ENV) $(VENV)/bin/python benchmarks/training_time.py

clean:
	rm -rf $(VENV) outputs build .pytest_cache .hypothesis .mypy_cache
	find . -name '__pycache__' -type d -prune -exec rm -rf {} +
	find . -name '*.egg-info' -type d -prune -exec rm -rf {} +
