"""Labelled data sets for the clustering benchmark.

Three sources, all returned as :class:`Dataset` (features ``X`` float64 ``(n, d)``, true labels ``y``
int64 ``(n,)``):

- the synthetic sets ``../shared/data/synthetic/seed{1,2,3}/{S1,S2,S3}.csv`` (1000 x 10, 7
  components, shaped like the paper's S1-S3), used as they are (no scaling, as in the paper);
- scikit-learn's bundled real sets (iris, wine, breast cancer, digits), standardized to zero mean
  and unit variance per feature; digits is then reduced by PCA to :data:`DIGITS_PCA_DIMS`
  dimensions (64 raw pixels, many constant, would give a 64-d Normal-Wishart with a near-singular
  scatter; 16 principal components keep about 73 % of the standardized variance);
- any CSV of numeric feature columns plus an integer-valued ``label`` column (:func:`load_csv`).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bench._common import SHARED_DATA

SYNTHETIC_DIR = SHARED_DATA / "synthetic"
SYNTHETIC_SEEDS: tuple[int, ...] = (1, 2, 3)
SYNTHETIC_NAMES: tuple[str, ...] = ("S1", "S2", "S3")
REAL_NAMES: tuple[str, ...] = ("iris", "wine", "breast_cancer", "digits")
DIGITS_PCA_DIMS = 16
LABEL_COLUMN = "label"


@dataclass(frozen=True)
class Dataset:
    """A labelled data set: ``X`` (n, d) float64 features, ``y`` (n,) int64 true labels 0..k-1."""

    name: str
    X: np.ndarray
    y: np.ndarray
    family: str = "csv"  # "synthetic", "real" or "csv": which group of rows it belongs to
    note: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.X.shape[0])

    @property
    def d(self) -> int:
        return int(self.X.shape[1])

    @property
    def k(self) -> int:
        """Number of true classes."""
        return int(np.unique(self.y).size)


def _validate(name: str, X: np.ndarray, y: np.ndarray) -> None:
    if X.ndim != 2 or X.shape[1] < 1:
        raise ValueError(f"{name}: features must be a 2-d array with at least one column, got shape {X.shape}")
    if X.shape[0] < 2:
        raise ValueError(f"{name}: need at least 2 rows, got {X.shape[0]}")
    if y.shape != (X.shape[0],):
        raise ValueError(f"{name}: {y.shape[0]} labels for {X.shape[0]} rows")
    bad = ~np.isfinite(X)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(
            f"{name}: {int(bad.sum())} non-finite feature value(s) (NaN or inf); first at row {row}, column {col}"
        )


def _encode_labels(name: str, labels: pd.Series) -> np.ndarray:
    """Map the label column to 0..k-1 (labels may be integers or strings; order of first sort)."""
    if labels.isna().any():
        row = int(np.flatnonzero(labels.isna().to_numpy())[0])
        raise ValueError(
            f"{name}: column '{LABEL_COLUMN}' has {int(labels.isna().sum())} missing value(s); first at row {row}"
        )
    if pd.api.types.is_float_dtype(labels):
        values = labels.to_numpy()
        if not np.all(np.isfinite(values)) or not np.all(values == np.round(values)):
            raise ValueError(
                f"{name}: column '{LABEL_COLUMN}' must hold class labels (integers or strings), got non-integer floats"
            )
    _, codes = np.unique(labels.to_numpy(), return_inverse=True)
    return codes.astype(np.int64)


def load_csv(path: str | Path, name: str | None = None, family: str = "csv") -> Dataset:
    """Read a CSV of numeric feature columns plus a ``label`` column.

    Raises ``ValueError`` naming the problem when the file has no ``label`` column, no feature
    column, a non-numeric feature column, a missing label, or a NaN/inf/empty feature value.
    """
    path = Path(path)
    name = name or path.stem
    if not path.is_file():
        raise FileNotFoundError(f"{name}: no such CSV file: {path}")
    try:
        frame = pd.read_csv(path)
    except (pd.errors.EmptyDataError, pd.errors.ParserError) as exc:
        raise ValueError(f"{name}: cannot parse {path} as CSV: {exc}") from exc
    frame.columns = [str(c).strip() for c in frame.columns]
    if LABEL_COLUMN not in frame.columns:
        raise ValueError(
            f"{name}: {path} has no '{LABEL_COLUMN}' column (columns: {', '.join(frame.columns) or 'none'})"
        )
    features = frame.drop(columns=[LABEL_COLUMN])
    if features.shape[1] == 0:
        raise ValueError(f"{name}: {path} has a '{LABEL_COLUMN}' column but no feature column")
    non_numeric = [c for c in features.columns if not pd.api.types.is_numeric_dtype(features[c])]
    if non_numeric:
        raise ValueError(f"{name}: feature column(s) not numeric: {', '.join(non_numeric)}")
    X = features.to_numpy(dtype=np.float64)
    y = _encode_labels(name, frame[LABEL_COLUMN])
    _validate(name, X, y)
    return Dataset(name=name, X=X, y=y, family=family, note=str(path), meta={"columns": list(features.columns)})


def synthetic_sets(
    seeds: Iterable[int] = SYNTHETIC_SEEDS, names: Sequence[str] = SYNTHETIC_NAMES, root: Path = SYNTHETIC_DIR
) -> list[Dataset]:
    """The shared synthetic sets, named ``seed<N>/<S>``, in seed-major order."""
    out = []
    for seed in seeds:
        for set_name in names:
            ds = load_csv(root / f"seed{seed}" / f"{set_name}.csv", name=f"seed{seed}/{set_name}", family="synthetic")
            out.append(
                Dataset(ds.name, ds.X, ds.y, family="synthetic", note=ds.note, meta={"seed": seed, "set": set_name})
            )
    return out


def standardize(X: np.ndarray) -> np.ndarray:
    """Zero mean, unit variance per column (constant columns are only centred)."""
    from sklearn.preprocessing import StandardScaler

    return StandardScaler().fit_transform(X)


def real_set(name: str, digits_pca_dims: int = DIGITS_PCA_DIMS) -> Dataset:
    """One of scikit-learn's bundled sets, standardized (digits: then PCA to ``digits_pca_dims``)."""
    from sklearn import datasets as skd
    from sklearn.decomposition import PCA

    loaders = {
        "iris": skd.load_iris,
        "wine": skd.load_wine,
        "breast_cancer": skd.load_breast_cancer,
        "digits": skd.load_digits,
    }
    if name not in loaders:
        raise ValueError(f"unknown real data set {name!r}; choose from {', '.join(loaders)}")
    bunch = loaders[name]()
    X = standardize(bunch.data.astype(np.float64))
    note = f"sklearn load_{name}, standardized"
    meta: dict = {"raw_dims": int(X.shape[1])}
    if name == "digits":
        pca = PCA(n_components=digits_pca_dims, random_state=0)
        X = pca.fit_transform(X)
        explained = float(pca.explained_variance_ratio_.sum())
        note += f", PCA to {digits_pca_dims} dims ({explained:.0%} of variance)"
        meta.update(pca_dims=digits_pca_dims, pca_explained_variance=explained)
    y = bunch.target.astype(np.int64)
    _validate(name, X, y)
    return Dataset(name=name, X=X, y=y, family="real", note=note, meta=meta)


def real_sets(names: Sequence[str] = REAL_NAMES, digits_pca_dims: int = DIGITS_PCA_DIMS) -> list[Dataset]:
    return [real_set(n, digits_pca_dims) for n in names]
