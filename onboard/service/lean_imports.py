"""Optional imports the onboard process does without: pandas.

scikit-learn imports pandas whenever it is installed (``sklearn.utils.fixes``), only to recognise
its data frames. The onboard loop hands scikit-learn NumPy arrays alone, and pandas is installed
here only for the benchmarks (``bench`` extra). Loaded anyway, pandas costs the process 28 MB
resident: ``import onboard.cli`` after torch leaves it at 379 MB with pandas and 351 MB without
(this machine; the soak's median fell by 34 MB with this and the renderer's 7 MB of noise frames,
docs/onboard.md, "Soak").

:func:`keep_out` puts a finder first on ``sys.meta_path`` that answers an import of such a module
with ``ModuleNotFoundError``, so its importer goes on without it, as on a vehicle where pandas is
not installed. (A ``None`` in ``sys.modules`` would not do: scikit-learn looks pandas up there to
test whether an input is a data frame.) ``python -m onboard`` calls it before anything imports
scikit-learn, and ``bench.soak`` and ``bench.loop`` do as it does. A module already imported is
left alone, so the call changes nothing in a process that uses it (a test session, a notebook).
"""
from __future__ import annotations

import importlib.abc
import sys
from collections.abc import Sequence
from types import ModuleType

__all__ = ["OPTIONAL_MODULES", "KeptOut", "keep_out"]

#: modules a dependency imports only if installed, which the onboard loop never uses
OPTIONAL_MODULES = ("pandas",)


class KeptOut(importlib.abc.MetaPathFinder):
    """Refuses to import the top-level packages ``names`` (and their submodules)."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = frozenset(names)

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> None:
        if fullname.partition(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {fullname!r}: kept out of the onboard process "
                                      f"(onboard.service.lean_imports)", name=fullname)
        return None


def keep_out(names: Sequence[str] = OPTIONAL_MODULES) -> list[str]:
    """Refuse every later import of each of ``names`` not imported already; returns those refused."""
    refused = [name for name in names if name not in sys.modules
               and not any(isinstance(f, KeptOut) and name in f.names for f in sys.meta_path)]
    if refused:
        sys.meta_path.insert(0, KeptOut(refused))
    return refused
