"""The onboard executable and its rooms (``docs/architecture.md``).

Importing the package asks OpenBLAS for one thread (``OPENBLAS_NUM_THREADS=1``, unless the
environment says otherwise), before numpy, scipy or OpenCV load theirs: the loop already runs a
pipeline thread, a worker thread and the drivers on a vehicle computer's few cores, and each of
the four BLAS pools these libraries bring spins its idle threads, which took most of a core from
the loop (``python -m bench.loop --camera prerendered --fps 30 --live-s 20 --long-s 0 --load 0``,
``docs/onboard.md``). The variable is read when a library loads, so it is set here, first.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
