"""The fleet model: onboard model files of several drives merged into one
(``python -m onboard model merge A.safetensors B.safetensors ... -o fleet.safetensors``).

Per learner (memory horizon), the INBC clusters of every file are pooled and the merge test runs
across them (:func:`inbc.pooling.merge_models`); each learner's memory samples (histograms,
labels, frames) come along, so every cluster keeps its label counts, and get the merged model's
point ids.

The projection: when every file holds the same projector (the drives continued one model, or
share a fleet projector), it is kept and the clusters are pooled in that space as they are.
Otherwise the projector is **re-fitted**: the projectors are incremental PCAs whose sufficient
statistics (count, sum, scatter of the Hellinger-transformed histograms) add, so the pooled
projector is the PCA of everything the drives saw; every memory sample is re-projected with it
and each model's clusters are rebuilt in the new space from their members (same partition,
exact statistics) before the merge test. Projectors with different settings or feature sizes
cannot be pooled and are refused, and so are files whose position blocks mean different things
(the ``position`` metadata, ``onboard.core.model_io``), which the merged file carries.
"""
from __future__ import annotations

from collections.abc import Sequence
from functools import reduce
from pathlib import Path
from typing import Any

import numpy as np
import torch

from inbc.model_file import ModelFileError, load, save
from inbc.pooling import merge_models
from onboard.core.model_io import (
    LEGACY_POSITION,
    POSITION,
    UNLABELLED,
    file_position,
    learner_names,
    projector_state,
    read_learner,
    read_projector,
)
from perception.projection import FeatureProjector


def _projector(paths: Sequence[Path], files: list[dict]) -> tuple[FeatureProjector, bool]:
    """The merged files' projector, and whether it is shared (else re-fitted from pooled statistics)."""
    states = [projector_state(path, sd) for path, sd in zip(paths, files)]
    first = states[0]
    if all(st.keys() == first.keys() and all(torch.equal(st[k], first[k]) for k in first) for st in states):
        return read_projector(paths[0], files[0]), True
    for path, sd, st in zip(paths, files, states):
        read_projector(path, sd)  # each one valid on its own
        if not torch.equal(st["settings"], first["settings"]) or st["scatter"].shape != first["scatter"].shape:
            raise ModelFileError(path, "its projector has other settings or feature sizes than the first file's")
    pooled = {"settings": first["settings"], **{k: reduce(torch.add, (st[k] for st in states))
                                                for k in ("count", "sum", "scatter")}}
    return FeatureProjector.from_state_dict(pooled), False


def merge_model_files(paths: Sequence[str | Path], out: str | Path) -> dict[str, Any]:
    """Merge onboard model files into ``out``; returns a summary (learners, clusters, projection)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("model merge needs at least one model file")
    files, names, positions = [], [], []
    for path in paths:
        sd, meta = load(path)
        files.append(sd)
        names += [n for n in learner_names(sd, meta) if n not in names]
        positions.append(file_position(meta))
        if positions[-1] != positions[0]:  # samples of one meaning never pool with another's
            raise ModelFileError(path, f"its position block ({positions[-1]}) is not the first file's ({positions[0]})")
    projector, shared = _projector(paths, files)
    out_sd = {f"projector.{k}": v for k, v in projector.state_dict().items()}
    summary: dict[str, Any] = {"projection": "shared" if shared else "re-fitted", "learners": {}}
    n_bins = projector.n_features_in_
    assert n_bins is not None  # read or pooled from fitted projectors
    for name in names:
        parts = [p for p in (read_learner(path, sd, name, n_bins, projector.n_components)
                             for path, sd in zip(paths, files)) if p is not None]
        if not parts:
            continue
        models, mems = [m for m, _ in parts], [mem for _, mem in parts]
        points = None if shared else [projector.transform(mem["features"]) for mem in mems]
        pooled = merge_models(models, points)
        out_sd.update({f"{name}.inbc.{k}": v for k, v in pooled.model.state_dict().items()})
        for k in ("features", "labels", "frames"):
            out_sd[f"{name}.memory.{k}"] = torch.from_numpy(np.concatenate([mem[k] for mem in mems]))
        out_sd[f"{name}.memory.keys"] = torch.from_numpy(np.concatenate(pooled.ids))
        unlabelled = [mem["unlabelled"] for mem in mems if "unlabelled" in mem]
        if unlabelled:  # every file's, in file order (a learner takes at most max_references, evenly spaced)
            out_sd[f"{name}.{UNLABELLED}"] = torch.from_numpy(np.concatenate(unlabelled))
        summary["learners"][name] = {"files": len(parts), "clusters_in": int(sum(m.n_clusters_ for m in models)),
                                     "clusters_out": pooled.model.n_clusters_,
                                     "samples": int(sum(len(m["keys"]) for m in mems))}
    meta = {"learners": ",".join(summary["learners"]), "merged_from": ",".join(p.name for p in paths)}
    if positions[0] != LEGACY_POSITION:
        meta[POSITION] = positions[0]
    path = save(out, out_sd, metadata=meta)
    summary["model"] = str(path)
    return summary
