# The two README commands: `make demo` and `make test`. Each does the whole set-up on a
# fresh machine (virtual environment, CPU torch, the package with every extra), then runs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# torch is pinned to the CPU build these machines hold; a plain `torch` requirement resolved
# with nothing installed would pull a CUDA build of several GB.
TORCH  := torch==2.13.0
export MPLBACKEND ?= Agg
export SDL_VIDEODRIVER ?= dummy

.PHONY: demo test lint bench clean clean-jit install docs

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check $(TORCH)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e ".[all]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/uavugv paper --out runs/demo

test: $(STAMP)
	$(BIN)/python -m pytest

# Benchmarks print tables; mpe2 and VMAS (the comparisons in throughput.py) are optional
# installs made here, without their dependencies: mpe2's pygame-ce would replace pygame,
# and VMAS's torch requirement could replace the CPU torch (VMAS needs only its light
# dependencies gym, gym-notices and six besides numpy and torch).
bench: $(STAMP)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps mpe2
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps vmas gym gym-notices six
	$(BIN)/python benchmarks/controller.py
	$(BIN)/python benchmarks/throughput.py

# The documentation site (docs/, Sphinx + furo + myst-nb) into docs/_build/html, warnings as
# errors. It shows the paper run of `make demo` (runs/demo), made first when missing, and
# executes the notebooks. UAVUGV_DOCS_QUICK=1 builds with small budgets.
DOCS_PAPER := $(if $(UAVUGV_DOCS_QUICK),,runs/demo/summary.json)

docs: $(STAMP) $(DOCS_PAPER)
	$(BIN)/python -m sphinx -W --keep-going -j auto -b html docs docs/_build/html

runs/demo/summary.json: | $(STAMP)
	$(BIN)/uavugv paper --out runs/demo

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis .ruff_cache

# numba's cache is keyed by the file of each compiled function: a kernel that inlines a
# helper from another module keeps its old machine code when only the helper's file
# changed (e.g. after a git pull). Drop the cached kernels; the next run recompiles them.
clean-jit:
	find uavugv_env -name '*.nbi' -delete -o -name '*.nbc' -delete
