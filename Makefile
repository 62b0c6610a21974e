# imulab — `make run` installs and serves on the simulated rig; `make test` runs everything.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: install frontend run test lint pytest bench chromium postgres clean notebooks api-types

install: $(VENV)/.installed frontend

$(VENV)/.installed: pyproject.toml setup.py backend/imulab/fusion/_core.c
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,learning,notebooks]'
	touch $@

frontend/node_modules/.installed: frontend/package.json frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund
	touch $@

frontend: frontend/node_modules/.installed
	cd frontend && npm run build

run: install
	mkdir -p var
	$(BIN)/imulab serve --host $(HOST) --port $(PORT) --rig sim --db var/imulab.sqlite --frontend frontend/dist

# The console's TypeScript types, generated from the server's OpenAPI schema (committed;
# the tests check they match the schema).
api-types: $(VENV)/.installed frontend/node_modules/.installed
	$(BIN)/python -m imulab.server.openapi > frontend/openapi.json
	cd frontend && npx openapi-typescript openapi.json -o src/api-types.ts

# The notebooks in JupyterLab, on the project's interpreter (their python3 kernel is this venv).
notebooks: install
	$(BIN)/jupyter lab --notebook-dir notebooks

# Debian's Chromium drives the browser tests (Playwright's own download does not work here).
chromium:
	@command -v chromium >/dev/null || { apt-get update -qq && apt-get install -y -qq chromium; }

# The storage tests start a real PostgreSQL server from Debian's package.
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null || \
		{ apt-get update -qq && apt-get install -y -qq postgresql; }

lint: $(VENV)/.installed frontend/node_modules/.installed
	$(BIN)/ruff check backend tests bench
	$(BIN)/ruff format --check backend tests bench
	$(BIN)/mypy
	cd frontend && npm run typecheck

# Two workers (the lab machine's two cores), tests handed out one at a time; a module with
# module-scoped fixtures (a served app, the browser) marks itself one xdist_group, so those
# are built once, on one worker.
pytest: install chromium postgres
	OPENBLAS_NUM_THREADS=1 $(BIN)/pytest -n 2 --dist loadgroup

test: install chromium postgres lint pytest

bench: $(VENV)/.installed
	$(BIN)/python bench/bench_sweep.py
	$(BIN)/python bench/bench_fit.py
	$(BIN)/python bench/bench_train.py
	$(BIN)/python bench/bench_emulated.py
	$(BIN)/python bench/bench_fusion.py
	$(BIN)/python bench/bench_live.py
	$(BIN)/python bench/bench_thermal.py
	$(BIN)/python bench/bench_time_to_accuracy.py
	$(BIN)/python bench/bench_rig.py
	$(BIN)/python bench/bench_noise.py
	$(BIN)/python bench/bench_cli_start.py
	$(BIN)/python bench/bench_gyro_sigma.py

clean:
	rm -rf $(VENV) frontend/node_modules frontend/dist var test-artifacts
