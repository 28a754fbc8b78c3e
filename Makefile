# stibvs: `make demo` is the main job, `make test` what CI runs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the run-time dependencies alone: all `make demo` needs (the tools of `make test` come on top)
RUNTIME := $(VENV)/.runtime

.PHONY: venv test lint layers typecheck pytest bench demo clean gate browser fuzz

venv: $(STAMP)

$(RUNTIME): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	touch $(RUNTIME)

$(STAMP): $(RUNTIME)
	$(BIN)/python -m pip install -q -e '.[dev,dist]'
	touch $(STAMP)

lint: venv
	$(BIN)/ruff check replay verify sim_recorder tests bench

# The layers: the import contracts of pyproject.toml ([tool.importlinter]).
layers: venv
	$(BIN)/lint-imports

typecheck: venv
	$(BIN)/mypy

# The report's browser test drives Debian's chromium through Playwright (never
# Playwright's own browser download).
CHROMIUM := /usr/bin/chromium
browser:
	test -x $(CHROMIUM) || apt-get install -y chromium || \
		(apt-get update && apt-get install -y chromium)

pytest: venv browser
	$(BIN)/pytest

test: lint layers typecheck pytest gate

# The project's own run gated against its CI budget: record a short
# scenario, replay it, gate it.
gate: venv
	$(BIN)/python -m verify.workflows.ci_gate

bench: venv
	$(BIN)/python -m bench.run

# 10 000 mutated logs and bags through stibvs-replay and stibvs-verify audit: the table of
# exit codes and faults in fuzz-results.txt, the faulty cases in fuzz-results.json.
fuzz: venv
	nice $(BIN)/python -m bench.fuzz

demo: $(RUNTIME)
	$(BIN)/python -m verify.workflows.demo

clean:
	rm -rf build dist *.egg-info .mypy_cache .ruff_cache .pytest_cache out report bench-results.json bench-results.txt fuzz-results.json fuzz-results.txt
