"""Projection of superpixel histograms to the few dimensions INBC clusters.

A full-covariance Normal-Wishart model over the raw 50- to 300-bin histograms is ill-posed (a
cluster of a few hundred superpixels cannot estimate a 50x50 covariance, and histograms live on a
simplex, so their covariance is singular). INBC therefore clusters ``FeatureProjector.transform(H)``
(default 8 dimensions), while the raw histograms stay for the Bhattacharyya classifier.

Method: principal components of the Hellinger-transformed histograms (``sqrt(H)``, on by default).
Euclidean distance between ``sqrt`` histograms is the Hellinger distance, ``sqrt(2 - 2 * BC)`` per
block with BC the Bhattacharyya coefficient, so the PCA keeps the directions along which the
classifier's Bhattacharyya geometry varies most.

Fitting: exact PCA from running sufficient statistics (sample count, sum and scatter matrix in
float64) updated by ``partial_fit`` from a warm-up and/or on-line, frame after frame, with an
optional forgetting factor for drifting scenes; the eigendecomposition (D x D, D ~ 50: well under
a millisecond) is redone after each update. Written here rather than with scikit-learn's
``IncrementalPCA`` because these statistics are exact (IncrementalPCA's are a low-rank
approximation), merge and decay trivially, save as three plain tensors (IncrementalPCA's state is
private attributes), and let us fix the eigenvector signs so that re-fitting does not flip axes.

Caveat for on-line use: every ``partial_fit`` moves the axes a little; features projected earlier
(and clusters learned on them) are in the old axes. Fit on a warm-up and stop, or update rarely.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch


class FeatureProjector:
    """Incremental PCA of (optionally Hellinger-transformed) histograms, scikit-learn style.

    Args:
        n_components: output dimension k.
        hellinger: project ``sqrt(H)`` instead of ``H`` (see the module docstring).
        whiten: scale each component to unit variance.
        forgetting: in ``(0, 1]``; before each ``partial_fit`` the accumulated statistics are
            multiplied by it (1 = plain running PCA over everything seen).

    Attributes (after fitting):
        mean_: ``(D,)`` float64, components_: ``(k, D)``, explained_variance_: ``(k,)``,
        n_samples_seen_: effective sample count (decayed when ``forgetting < 1``).
    """

    def __init__(
        self, n_components: int = 8, hellinger: bool = True, whiten: bool = False, forgetting: float = 1.0
    ) -> None:
        if n_components < 1:
            raise ValueError(f"n_components must be >= 1, got {n_components}")
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting}")
        self.n_components = int(n_components)
        self.hellinger = bool(hellinger)
        self.whiten = bool(whiten)
        self.forgetting = float(forgetting)
        self._count = 0.0
        self._sum: torch.Tensor | None = None
        self._scatter: torch.Tensor | None = None
        self.mean_: torch.Tensor | None = None
        self.components_: torch.Tensor | None = None
        self.explained_variance_: torch.Tensor | None = None

    # ---------------------------------------------------------------- fitting

    @property
    def n_samples_seen_(self) -> float:
        return self._count

    @property
    def n_features_in_(self) -> int | None:
        return None if self._sum is None else int(self._sum.shape[0])

    def _prepare(self, H: np.ndarray | torch.Tensor) -> torch.Tensor:
        X = torch.as_tensor(np.asarray(H) if not isinstance(H, torch.Tensor) else H).to(torch.float64)
        if X.ndim != 2 or X.shape[0] == 0:
            raise ValueError(f"H must be a non-empty (n, D) array, got shape {tuple(X.shape)}")
        if not torch.isfinite(X).all():
            raise ValueError("H contains NaN or infinite values")
        if self.hellinger:
            if (X < 0).any():
                raise ValueError("H has negative entries; the Hellinger transform needs histograms")
            X = X.sqrt()
        if self._sum is not None and X.shape[1] != self._sum.shape[0]:
            raise ValueError(f"H has {X.shape[1]} features, the projector was fitted on {self._sum.shape[0]}")
        return X

    def partial_fit(self, H: np.ndarray | torch.Tensor) -> FeatureProjector:
        """Add the rows of ``H`` ``(n, D)`` to the statistics and refresh the components."""
        X = self._prepare(H)
        if self._sum is None or self._scatter is None:  # set together
            d = X.shape[1]
            if self.n_components > d:
                raise ValueError(f"n_components={self.n_components} exceeds the {d} features")
            self._sum = torch.zeros(d, dtype=torch.float64)
            self._scatter = torch.zeros(d, d, dtype=torch.float64)
        elif self.forgetting < 1.0:
            self._count *= self.forgetting
            self._sum *= self.forgetting
            self._scatter *= self.forgetting
        self._count += float(X.shape[0])
        self._sum += X.sum(dim=0)
        self._scatter += X.T @ X
        self._refresh()
        return self

    def fit(self, H: np.ndarray | torch.Tensor) -> FeatureProjector:
        """Forget everything and fit on ``H`` ``(n, D)``."""
        self._count, self._sum, self._scatter = 0.0, None, None
        return self.partial_fit(H)

    def _refresh(self) -> None:
        assert self._sum is not None and self._scatter is not None
        mean = self._sum / self._count
        cov = self._scatter / self._count - torch.outer(mean, mean)
        cov = 0.5 * (cov + cov.T)
        evals, evecs = torch.linalg.eigh(cov)  # ascending
        order = torch.argsort(evals, descending=True)[: self.n_components]
        comps = evecs[:, order].T.contiguous()  # (k, D)
        # Deterministic sign: the largest-magnitude loading of each component is positive.
        pivot = comps.abs().argmax(dim=1)
        signs = torch.sign(comps[torch.arange(comps.shape[0]), pivot])
        signs[signs == 0] = 1.0
        self.mean_ = mean
        self.components_ = comps * signs[:, None]
        self.explained_variance_ = evals[order].clamp_min(0.0)

    # ---------------------------------------------------------------- using

    def transform(self, H: np.ndarray | torch.Tensor) -> np.ndarray:
        """``(n, D)`` histograms -> ``(n, k)`` float32 projected features."""
        if self.components_ is None or self.mean_ is None or self.explained_variance_ is None:  # set together
            raise ValueError("FeatureProjector is not fitted: call partial_fit or fit first")
        X = self._prepare(H)
        Z = (X - self.mean_) @ self.components_.T
        if self.whiten:
            Z = Z / self.explained_variance_.clamp_min(1e-12).sqrt()
        return Z.to(torch.float32).numpy()

    def fit_transform(self, H: np.ndarray | torch.Tensor) -> np.ndarray:
        return self.fit(H).transform(H)

    # ---------------------------------------------------------------- state

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to resume: settings and sufficient statistics, as tensors."""
        if self._sum is None or self._scatter is None:
            raise ValueError("FeatureProjector is not fitted; nothing to save")
        return {
            "settings": torch.tensor(
                [self.n_components, float(self.hellinger), float(self.whiten), self.forgetting], dtype=torch.float64
            ),
            "count": torch.tensor([self._count], dtype=torch.float64),
            "sum": self._sum.clone(),
            "scatter": self._scatter.clone(),
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> FeatureProjector:
        missing = {"settings", "count", "sum", "scatter"} - set(state)
        if missing:
            raise ValueError(f"projector state lacks {sorted(missing)}")
        k, hellinger, whiten, forgetting = state["settings"].tolist()
        proj = cls(int(k), bool(hellinger), bool(whiten), float(forgetting))
        proj._count = float(state["count"][0])
        proj._sum = state["sum"].to(torch.float64).clone()
        proj._scatter = state["scatter"].to(torch.float64).clone()
        d = proj._sum.shape[0]
        if proj._scatter.shape != (d, d) or proj._count <= 0:
            raise ValueError("projector state is inconsistent (scatter shape or count)")
        proj._refresh()
        return proj

    def save(self, path: str | os.PathLike) -> None:
        """Write the state as safetensors, atomically (temporary file + rename)."""
        from safetensors.torch import save

        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.unlink(missing_ok=True)
        tmp.write_bytes(save(self.state_dict()))  # created with the umask's mode (save_file forces 0600)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> FeatureProjector:
        from safetensors.torch import load_file

        return cls.from_state_dict(load_file(str(path)))

    def __repr__(self) -> str:
        return (
            f"FeatureProjector(n_components={self.n_components}, hellinger={self.hellinger}, "
            f"whiten={self.whiten}, forgetting={self.forgetting}, n_samples_seen={self._count:g})"
        )
