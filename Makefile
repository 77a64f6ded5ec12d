# Set-up on a fresh machine is part of every target: the venv is created or reused, and installed
# from the lock (every package at a pinned version and sha256 hash; `make lock` refreshes it).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
LOCK_FAST_SLIC := requirements-fast-slic.lock
TOOLS := .venv-lock
# `make lock LOCK_FLAGS=--upgrade` moves every pin to the newest release the ranges allow
LOCK_FLAGS ?=
PIP_COMPILE = $(TOOLS)/bin/pip-compile --quiet --generate-hashes --strip-extras --no-emit-index-url \
	--no-emit-find-links $(LOCK_FLAGS)

.PHONY: demo demo-clustering test bench-clustering venv lock clean

$(STAMP): pyproject.toml $(LOCK) $(LOCK_FAST_SLIC)
	$(PY) -m venv $(VENV)
	# every dependency, build tools included, from the lock; torch is the CPU build on this disk
	# (torch==2.13.0+cpu by its hash: anything else is refused rather than a CUDA build downloaded)
	$(BIN)/pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	# fast-slic (the fastest superpixel backend) only builds with Cython preinstalled and no
	# build isolation, so it cannot be a declared dependency: its own lock, after the first
	$(BIN)/pip install --quiet --no-deps --no-build-isolation --require-hashes -r $(LOCK_FAST_SLIC)
	$(BIN)/pip check
	touch $(STAMP)

venv: $(STAMP)

# re-resolve the lock from pyproject.toml (existing pins kept where they still fit)
lock:
	$(PY) -m venv $(TOOLS)
	$(TOOLS)/bin/pip install --quiet pip-tools==7.7.0 cython setuptools wheel
	$(PIP_COMPILE) --allow-unsafe --extra test --extra bench --extra fleet --output-file $(LOCK) \
		pyproject.toml requirements-build.in
	$(PIP_COMPILE) --no-build-isolation --output-file $(LOCK_FAST_SLIC) requirements-fast-slic.in

demo: $(STAMP)
	$(BIN)/python -m onboard

demo-clustering: $(STAMP)
	$(BIN)/python -m bench.clustering --quick

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# the suite on TEST_WORKERS processes (pytest-xdist), each test file on one of them, so its
# module fixtures (simulated scenes, drives) are built once
TEST_WORKERS ?= 2
test: lint
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile tests

bench-clustering: $(STAMP)
	$(BIN)/python -m bench.clustering

clean:
	rm -rf $(VENV) $(TOOLS)
