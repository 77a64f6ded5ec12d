"""Benchmarks: each module is a command (``python -m bench.NAME``) that prints tables and writes
``bench/results/NAME.json``. Importing the package asks OpenBLAS for one thread, as the onboard
executable does (``onboard/__init__.py``), before numpy loads it."""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
