"""A pipeline's learned state on disk: :func:`save_model`, :func:`load_model` (resume), and
:func:`load_fleet_prior` (a model file kept as the frozen long-term memory).

The file is :mod:`inbc.model_file`'s safetensors (atomic, checksummed, finite values only); its
parts are checked against each other by :mod:`onboard.core.model_io` before anything changes.
"""
from __future__ import annotations

from pathlib import Path

from inbc import model_file
from inbc.model_file import ModelFileError
from onboard.core.model_io import POSITION, check_position, read_learner, read_projector
from onboard.core.pipeline import Pipeline

__all__ = ["load_fleet_prior", "load_model", "save_model"]


def save_model(pipeline: Pipeline, path: str | Path) -> Path:
    """Write :meth:`Pipeline.state_dict` with :func:`inbc.model_file.save`: safetensors, atomic
    (fsync'd temporary file, rename, fsync of the folder), checksummed, finite values only, mode
    from the umask. Raises ``ValueError`` when nothing is learned yet."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return model_file.save(path, pipeline.state_dict(),
                           metadata={"learners": ",".join(lr.name for lr in pipeline.learners),
                                     POSITION: pipeline.position_layout})


def load_model(pipeline: Pipeline, path: str | Path) -> None:
    """Resume ``pipeline`` from :func:`save_model`'s file: the projector is fixed, each learner's
    memory refilled.

    Restored samples take the time of the first message fed after loading (they age out of the
    memory window from then on). Learners absent from the file start empty. A file whose position
    block means other than the configuration's (``onboard.core.model_io.check_position``) is
    refused. The file is checked by :func:`inbc.model_file.load` before anything is allocated,
    then every part against the others; any problem raises one ``ModelFileError`` (a
    ``ValueError``) naming the file and the problem, and the pipeline is left unchanged.
    """
    path = Path(path)
    sd, meta = model_file.load(path)
    projector = read_projector(path, sd)
    if projector.n_features_in_ != pipeline.feature_dim:
        raise ModelFileError(path, f"model features have {projector.n_features_in_} bins, "
                                   f"this configuration makes {pipeline.feature_dim}")
    check_position(path, meta, pipeline.position_layout)
    parts = []
    for lr in pipeline.learners:
        part = read_learner(path, sd, lr.name, pipeline.feature_dim, projector.n_components)
        if part is not None:
            model, mem = part
            parts.append((lr, model, mem["features"], mem["labels"], mem["keys"], mem["frames"], mem.get("unlabelled")))
    pipeline.restore(projector, parts)


def load_fleet_prior(pipeline: Pipeline, path: str | Path, margin: float | None = None) -> None:
    """Keep the model file ``path`` as the learners' frozen fleet prior (the key
    ``learner.fleet_prior`` does this when the pipeline is built), without touching their memory,
    projector or INBC models. ``margin``: the rule's (default
    :data:`onboard.core.fleet_prior.DEFAULT_MARGIN`). Raises ``ModelFileError`` as
    :func:`load_model`; nothing changes then."""
    pipeline.set_fleet_prior(pipeline.fleet_prior_from_file(path, margin))
