# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# small matrices: one BLAS thread is faster and immune to a busy machine
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
STAMP := $(VENV)/.installed

.PHONY: demo study test test-slow test-ray lint docs venv warm clean bench

# the venv's own pip (Python 3.11's) installs editable projects; no upgrade round-trip
$(BIN)/python:
	$(PY) -m venv $(VENV)

# torch 2.13.0 first: its CPU wheel lies on this machine's disk (TORCH_WHEELS; pip's config
# finds it too), and a bare `torch` would pull a CUDA build. Then the project. Both by uv, which
# installs in parallel and does not byte-compile (torch 4 s against pip's 30 s, the project 11 s
# against about 2 minutes: docs/testing.md); each falls back to pip if uv cannot (no PyPI, no
# wheel on disk). UV_VERSION pins the installer.
UV_VERSION ?= 0.13.15
TORCH_WHEELS ?= /opt/wheels
UV := $(BIN)/uv pip install --python $(BIN)/python
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -q uv==$(UV_VERSION) || true
	$(UV) --find-links $(TORCH_WHEELS) 'torch==2.13.0+cpu' || $(BIN)/pip install torch==2.13.0
	$(UV) -e '.[dev]' || $(BIN)/pip install -e '.[dev]'
	touch $(STAMP)

# compile the numba kernels once, so the first env step loads them (swq_gym/warm.py; a few
# seconds when the cache is warm)
warm: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m swq_gym.warm

venv: $(STAMP) warm

lint: $(STAMP)
	$(BIN)/ruff check swq_gym tests $(wildcard agents scripts examples)
	$(BIN)/mypy

# the docs site (mkdocs.yml), built outside the tree; --strict fails on any broken link
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -d $(VENV)/site

# lint, the docs site and the kernels' warm-up side by side (each one process: they share no
# files), then the tests on every core
test: $(STAMP)
	$(MAKE) --no-print-directory -j3 --output-sync=target lint docs warm
	MPLBACKEND=Agg $(BIN)/pytest -q -n auto --dist loadgroup --durations=20

test-slow: $(STAMP)
	MPLBACKEND=Agg $(BIN)/pytest -q -m slow

# the Ray backend of `swq-gym sweep` (optional extra), on a local 2-CPU cluster
test-ray: $(STAMP)
	$(BIN)/pip install -e '.[dev,ray]'
	MPLBACKEND=Agg $(BIN)/pytest -q -m ray

demo: $(STAMP) warm
	MPLBACKEND=Agg $(BIN)/python -m swq_gym.experiments.demo --out results

# the demo at full size: longer training, more evaluation episodes (tens of minutes)
study: $(STAMP) warm
	MPLBACKEND=Agg $(BIN)/python -m swq_gym.experiments.demo --out results/study \
		--timesteps 100000 --episodes 60

bench: $(STAMP) warm
	$(BIN)/swq-gym bench --envs --out results/bench.json
	$(BIN)/python scripts/bench_sweep.py --out results/bench_sweep.json
	$(BIN)/python scripts/bench_search.py --out results/bench_search.json
	$(BIN)/python scripts/bench_yardstick.py --out results/bench_yardstick.json
	$(BIN)/python scripts/bench_cold_start.py --out results/bench_cold_start.json

clean:
	rm -rf $(VENV) results .pytest_cache .mypy_cache
