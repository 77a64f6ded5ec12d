"""The onboard model file's parts, read back and checked against each other.

Layout (what ``Pipeline.state_dict`` writes): ``projector.<key>`` (the feature projector's
statistics), and per learner ``NAME.inbc.<key>`` (its INBC state dict) and ``NAME.memory.features``
``(N, B)``, ``.labels``, ``.keys`` (the samples' INBC point ids), ``.frames`` ``(N,)``, and for a
learner that learns from the unlabelled near field (``learner.classifier`` "pu" or "knn_pu")
``NAME.unlabelled.features`` ``(U, B)``, the rows its PU learner is fitted on
(``Learner.unlabelled_rows``); in the metadata, ``learners`` (their names in order) and
``position`` (what the histograms' position block means,
``onboard.core.pipeline.position_layout``: a file without it was written before the
ground-distance block, so its block, if it has one, is the image row). The file itself is checked
by :func:`inbc.model_file.load` first; every problem here is one
:class:`inbc.model_file.ModelFileError` naming the file.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from inbc import INBC
from inbc.model_file import ModelFileError
from perception.projection import FeatureProjector

MEMORY = ("features", "labels", "keys", "frames")
UNLABELLED = "unlabelled.features"  # after ``NAME.``; optional
POSITION = "position"  # the metadata key of the position block's meaning
#: what a file without ``POSITION`` holds (written before the ground-distance block)
LEGACY_POSITION = "not recorded (the image row, or none: written before the ground-distance block)"


def file_position(meta: Mapping[str, str]) -> str:
    """What a file's position block means (``LEGACY_POSITION`` when it does not say)."""
    return meta.get(POSITION, LEGACY_POSITION)


def check_position(path: Path, meta: Mapping[str, str], expected: str) -> None:
    """Refuse a file whose position block means other than ``expected`` (the loading pipeline's
    ``position_layout``), once its histogram size has been found to match. A file that does not
    say was written with the image-row block or none, so it loads where the configuration makes
    one of those (the size decides which) and is refused, with what to set, where it makes the
    ground distance."""
    got = meta.get(POSITION)
    if got is None:
        if expected == "none" or expected.startswith("image row"):
            return
        raise ModelFileError(path, f"its position block is the image row (written before the ground-distance "
                                   f"block), this configuration makes the {expected}: set "
                                   f"perception.position_block = \"row\" to use it, or learn afresh")
    if got != expected:
        raise ModelFileError(path, f"its position block is the {got}, this configuration makes the {expected}")


def projector_state(path: Path, sd: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    state = {k.split(".", 1)[1]: v for k, v in sd.items() if k.startswith("projector.")}
    if not state:
        raise ModelFileError(path, "not an onboard model (no projector)")
    return state


def read_projector(path: Path, sd: Mapping[str, torch.Tensor]) -> FeatureProjector:
    try:
        return FeatureProjector.from_state_dict(projector_state(path, sd))
    except (KeyError, ValueError, RuntimeError, TypeError) as exc:
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(path, f"projector: {exc}") from None


def learner_names(sd: Mapping[str, torch.Tensor], meta: Mapping[str, str]) -> list[str]:
    """The learners of a file: its metadata's order, then any other ``NAME.inbc.`` prefix."""
    names = [n for n in meta.get("learners", "").split(",") if n]
    return names + sorted({k.split(".")[0] for k in sd if ".inbc." in k} - set(names))


def _check_memory(path: Path, name: str, mem: dict[str, np.ndarray]) -> None:
    """The memory's values: histograms (non-negative), labels 0/1, integer keys and frames."""
    f, labels = mem["features"], mem["labels"]
    problems = [
        f"features are {f.dtype}, not floating point" if f.dtype.kind != "f" else
        f"features hold {int((f < 0).sum())} negative bin(s)" if (f < 0).any() else "",
        f"labels hold {sorted(set(np.unique(labels).tolist()) - {0, 1})[:5]} (only 0 and 1)"
        if labels.dtype.kind not in "biuf" or not np.isin(labels, (0, 1)).all() else "",
        *(f"{k} are {mem[k].dtype}, not integers" for k in ("keys", "frames") if mem[k].dtype.kind not in "iu"),
    ]
    bad = [p for p in problems if p]
    if bad:
        raise ModelFileError(path, f"{name} memory: " + "; ".join(bad))


def read_learner(path: Path, sd: Mapping[str, torch.Tensor], name: str, n_bins: int,
                 n_components: int) -> tuple[INBC, dict[str, np.ndarray]] | None:
    """Learner ``name``'s INBC model and memory (``MEMORY`` arrays in the order of the model's
    point ids, and ``"unlabelled"`` when the file holds them), checked against each other and the
    projector; None if the file has no such learner."""
    pre = f"{name}."
    inbc_sd = {k[len(pre) + 5:]: v for k, v in sd.items() if k.startswith(pre + "inbc.")}
    if not inbc_sd:
        return None
    try:
        model = INBC().load_state_dict(inbc_sd)
        mem = {k: sd[f"{pre}memory.{k}"].numpy() for k in MEMORY}
    except KeyError as exc:
        raise ModelFileError(path, f"lacks {exc.args[0]!r}") from None
    except ValueError as exc:
        raise ModelFileError(path, f"{name} learner: {exc}") from None
    n = len(mem["keys"])
    if mem["features"].shape != (n, n_bins) or any(mem[k].shape != (n,) for k in ("labels", "keys", "frames")):
        raise ModelFileError(path, f"{name} memory: " + ", ".join(f"{k} {mem[k].shape}" for k in MEMORY)
                             + f" (expected {n} samples of {n_bins} bins)")
    _check_memory(path, name, mem)
    saved = sd.get(pre + UNLABELLED)
    unlabelled = None if saved is None else saved.numpy()
    if unlabelled is not None and (unlabelled.ndim != 2 or unlabelled.shape[1] != n_bins
                                   or unlabelled.dtype.kind != "f" or (unlabelled < 0).any()):
        raise ModelFileError(path, f"{name} unlabelled: {unlabelled.dtype} {unlabelled.shape}, not non-negative "
                                   f"histograms of {n_bins} bins")
    order = np.argsort(mem["keys"], kind="stable")
    if not np.array_equal(mem["keys"][order], model.point_ids_):
        raise ModelFileError(path, f"{name} memory: its keys are not the INBC point ids")
    if model.n_clusters_ and model.n_features_in_ != n_components:
        raise ModelFileError(path, f"{name} learner: INBC has {model.n_features_in_} dimensions, "
                                   f"the projector makes {n_components}")
    out = {k: v[order] for k, v in mem.items()}
    if unlabelled is not None:
        out["unlabelled"] = unlabelled
    return model, out
