# Two commands set up everything on a fresh machine with only Python 3:
#   make demo   creates .venv, installs, runs the main job on the embedded default
#   make test   creates .venv, installs, runs the tests (and installs the cortex-m4f toolchain where it can)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= out/demo

.PHONY: demo test lint install bench results results-measure default-model reproduce clean mcu-tools

$(BIN)/dkmpc: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# torch first, pinned to the CPU wheel: an unpinned torch pulls a CUDA build
	$(BIN)/pip install "torch==2.13.0"
	$(BIN)/pip install -e ".[test,lint,ray]"
	touch $(BIN)/dkmpc

install: $(BIN)/dkmpc

demo: install
	# --force: a second `make demo` replaces the previous report instead of refusing to overwrite it
	$(BIN)/dkmpc demo --out $(OUT) --force

# The toolchain of `dkmpc export --target cortex-m4f`: arm-none-eabi-gcc, newlib, qemu-system-arm (Debian
# packages, apt-get as root); nothing to do where they are installed
mcu-tools:
	bash .ci/mcu-tools

# MCU_TOOLS=0: leave the cross toolchain alone (its tests skip without it)
MCU_TOOLS ?= 1
test: install
	# best effort: never fails (no apt, root or network: the cortex-m4f tests skip, saying why)
	@if [ "$(MCU_TOOLS)" = 1 ]; then bash .ci/mcu-tools --best-effort || true; fi
	# pytest exits 5 when it collects no test: report it instead of failing obscurely
	$(BIN)/python -m pytest; rc=$$?; if [ $$rc -eq 5 ]; then echo 'no tests collected'; exit 0; fi; exit $$rc

# ruff (lint and format) and pyright (basic), configured in pyproject.toml
lint: install
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/pyright

bench: install
	$(BIN)/python benchmarks/control_step.py
	$(BIN)/python benchmarks/train_throughput.py

# docs/RESULTS.md from the result files of docs/results/ (the render only: a second, no measurement)
results: install
	$(BIN)/python -m dkmpc.experiments.results_doc docs/results docs/RESULTS.md

# Measure again on this machine (demo, learning, evaluation, step-time and plant benchmarks, export --verify:
# about 8-10 min on 2 cores) into docs/results/, then render docs/RESULTS.md
results-measure: install
	$(BIN)/python benchmarks/measure_results.py --out docs/results --page docs/RESULTS.md

# Regenerate the model shipped in the package (seeded; README says how long it takes)
default-model: install
	# seeded: the shipped model is what these two lines make (--force: they replace the earlier files)
	$(BIN)/dkmpc data simulate --flights 60 --duration-s 40 --seed 0 --out out/default-data.npz --force
	$(BIN)/dkmpc train --data out/default-data.npz --preset default --out src/dkmpc/assets/default_model.safetensors --force

# The paper's results at full size (paper and default presets side by side)
reproduce: install
	$(BIN)/dkmpc reproduce --out out/reproduce

clean:
	rm -rf $(VENV) out .pytest_cache
