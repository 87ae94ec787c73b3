# Entry points a user types. Every target sets the machine up first (idempotent).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-done

.PHONY: setup demo test lint bench
setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh scripts/install_system_deps.sh
	bash scripts/setup.sh $(VENV)
	touch $(STAMP)

demo: setup          ## the main job on the embedded default (no downloads, no GPU)
	$(PY) -m movebench.cli.quickstart

test: setup lint     ## lint, types, then the whole test suite
	$(PY) -m pytest -q

lint: setup          ## ruff on the repo, mypy on ppc_opt and solvers (pyproject.toml configures both)
	$(PY) -m ruff check .
	$(PY) -m mypy

bench: setup         ## latency / throughput tables (see docs/benchmarks.md)
	$(PY) benchmarks/latency.py
	$(PY) benchmarks/solvers_latency.py
	$(PY) benchmarks/kinematics_throughput.py
	$(PY) benchmarks/env_throughput.py
