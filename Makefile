# Set-up on a fresh machine is part of every target: the venv is created or reused.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo demo-clustering test bench-clustering venv clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, pinned: the CPU build lies on this disk.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[test,bench,fleet]'
	# fast-slic (the fastest superpixel backend) only builds with Cython preinstalled and no
	# build isolation, so it cannot be a declared dependency.
	$(BIN)/pip install --quiet cython
	$(BIN)/pip install --quiet --no-build-isolation fast-slic
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m onboard

demo-clustering: $(STAMP)
	$(BIN)/python -m bench.clustering --quick

test: $(STAMP)
	$(BIN)/python -m pytest tests

bench-clustering: $(STAMP)
	$(BIN)/python -m bench.clustering

clean:
	rm -rf $(VENV)
