"""Cluster labels (eq. 22) and the Bhattacharyya k-nearest-neighbour classifier (eq. 23).

INBC groups the labelled training samples (traversable footprint samples, non-traversable event
samples) into clusters; each cluster takes the majority label of its samples (eq. 22), and every
new superpixel is classified by a vote of the ``k`` cluster representatives whose histograms are
nearest to its own in Bhattacharyya distance (eq. 23).

This module knows nothing of robots or images: it takes histograms (rows of non-negative bins,
normalized per block) and integer labels, as numpy arrays or torch tensors.

Label convention everywhere: ``1`` traversable, ``0`` non-traversable, ``-1`` unknown (a cluster
with no labelled sample).
"""
from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse
import torch
from sklearn.utils.validation import check_is_fitted

from inbc.traversability import CLASSES, NON_TRAVERSABLE, TRAVERSABLE, UNKNOWN, TraversabilityClassifier, check_labels

__all__ = [
    "BhattacharyyaKNN",
    "ClusterLabels",
    "bhattacharyya_distance",
    "cluster_labels",
]

Blocks = Sequence[slice] | Sequence[int] | Sequence[tuple[int, int]] | Mapping[str, slice] | None


class ClusterLabels(NamedTuple):
    """Result of :func:`cluster_labels`.

    Attributes:
        labels: ``(K,)`` int64, 1 traversable, 0 non-traversable, -1 for a cluster with no sample.
        nontraversable_fraction: ``(K,)`` float64, ``N_k^o / N_k`` (NaN where ``N_k = 0``).
        counts: ``(K,)`` int64, ``N_k``, the number of samples in each cluster.
    """

    labels: np.ndarray
    nontraversable_fraction: np.ndarray
    counts: np.ndarray


def _as_numpy(x: Any, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    try:
        return np.asarray(x)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name} is not array-like: {exc}") from exc


def cluster_labels(
    cluster_of_sample: Any, sample_labels: Any, n_clusters: int | None = None, threshold: float = 0.5
) -> ClusterLabels:
    """Label each cluster by the share of non-traversable samples in it (the paper's eq. 22).

    A cluster ``k`` is non-traversable when ``N_k^o / N_k >= threshold`` (0.5 in the paper: a tie
    goes to non-traversable, the cautious side), traversable otherwise, and unknown (-1) when it
    holds no labelled sample.

    Args:
        cluster_of_sample: ``(N,)`` integer cluster index of each sample, in ``[0, n_clusters)``.
        sample_labels: ``(N,)`` label of each sample, 1 traversable or 0 non-traversable.
        n_clusters: ``K``; default ``max(cluster_of_sample) + 1``.
        threshold: the non-traversable share at and above which a cluster is non-traversable.

    Returns:
        :class:`ClusterLabels` with ``labels (K,)``, ``nontraversable_fraction (K,)``, ``counts (K,)``.

    Raises:
        ValueError: on mismatched lengths, non-integer or out-of-range cluster indices, labels
            other than 0/1, or a threshold outside ``(0, 1]``.
    """
    clusters = _as_numpy(cluster_of_sample, "cluster_of_sample")
    labels = _as_numpy(sample_labels, "sample_labels")
    if clusters.ndim != 1 or labels.ndim != 1:
        raise ValueError(
            f"cluster_of_sample and sample_labels must be 1-D, got shapes {clusters.shape} and {labels.shape}"
        )
    if clusters.shape[0] != labels.shape[0]:
        raise ValueError(
            f"cluster_of_sample has {clusters.shape[0]} entries but sample_labels has {labels.shape[0]}"
        )
    if clusters.size and not np.issubdtype(clusters.dtype, np.integer):
        if not np.all(np.isfinite(clusters)) or not np.all(clusters == np.round(clusters)):
            raise ValueError("cluster_of_sample must hold integer cluster indices")
    clusters = clusters.astype(np.int64)
    if clusters.size and clusters.min() < 0:
        raise ValueError(f"cluster_of_sample holds a negative cluster index ({clusters.min()})")
    if labels.size and not np.all(np.isin(labels, (0, 1))):
        raise ValueError("sample_labels must be 1 (traversable) or 0 (non-traversable)")
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    if n_clusters is None:
        n_clusters = int(clusters.max()) + 1 if clusters.size else 0
    elif n_clusters < 0:
        raise ValueError(f"n_clusters must be >= 0, got {n_clusters}")
    if clusters.size and clusters.max() >= n_clusters:
        raise ValueError(f"cluster index {clusters.max()} out of range for n_clusters={n_clusters}")

    counts = np.bincount(clusters, minlength=n_clusters).astype(np.int64)
    n_obstacle = np.bincount(clusters, weights=(labels == NON_TRAVERSABLE), minlength=n_clusters)
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(counts > 0, n_obstacle / np.maximum(counts, 1), np.nan)
    out = np.full(n_clusters, UNKNOWN, dtype=np.int64)
    has = counts > 0
    # Compare counts, not the float fraction, so the 0.5 boundary is exact: N_o >= t * N.
    out[has] = np.where(n_obstacle[has] >= threshold * counts[has], NON_TRAVERSABLE, TRAVERSABLE)
    return ClusterLabels(out, fraction, counts)


def _block_slices(blocks: Blocks, n_bins: int) -> list[slice]:
    """Normalize ``blocks`` (slices, block sizes, or (start, stop) pairs) to slices covering bins."""
    if blocks is None:
        return [slice(0, n_bins)]
    items: list[Any] = list(blocks.values()) if isinstance(blocks, Mapping) else list(blocks)
    if not items:
        raise ValueError("blocks must name at least one block")
    out: list[slice] = []
    if all(isinstance(b, (int, np.integer)) for b in items):
        start = 0
        for size in items:
            if size <= 0:
                raise ValueError(f"block sizes must be positive, got {items}")
            out.append(slice(start, start + int(size)))
            start += int(size)
    else:
        for b in items:
            if isinstance(b, slice):
                if b.step not in (None, 1):
                    raise ValueError("block slices must be contiguous (step 1)")
                start, stop = b.start or 0, b.stop
            elif isinstance(b, (tuple, list)) and len(b) == 2:
                start, stop = int(b[0]), int(b[1])
            else:
                raise ValueError(f"a block must be a slice, a (start, stop) pair or a size, got {b!r}")
            if stop is None or not 0 <= start < stop:
                raise ValueError(f"block {b!r} is empty or open-ended")
            out.append(slice(int(start), int(stop)))
    if max(s.stop for s in out) > n_bins:
        raise ValueError(f"blocks reach bin {max(s.stop for s in out)} but histograms have {n_bins} bins")
    return out


def _as_histograms(x: Any, name: str) -> torch.Tensor:
    """(n, B) float64 tensor of finite, non-negative bins (a (B,) row is promoted to (1, B))."""
    if isinstance(x, torch.Tensor):
        t = x.detach().to("cpu", torch.float64)
    elif scipy.sparse.issparse(x):
        raise ValueError(f"{name}: sparse input is not supported; histograms are dense (n, B) arrays")
    else:
        arr = np.asarray(x)
        if np.iscomplexobj(arr):
            raise ValueError(f"Complex data not supported: {name} must hold real histogram bins")
        if not (np.issubdtype(arr.dtype, np.number) or arr.dtype in (bool, object)):
            raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
        try:
            arr = arr.astype(np.float64, copy=False)
        except (TypeError, ValueError) as exc:  # an object array holding something else than numbers
            raise ValueError(f"{name} must be numeric: {exc}") from None
        t = torch.from_numpy(arr if arr.flags.writeable else arr.copy())  # torch warns on read-only memory
    if t.ndim == 1:
        t = t.unsqueeze(0)
    if t.ndim != 2:
        raise ValueError(f"{name} must have shape (n, B), got {tuple(t.shape)}")
    if t.shape[1] == 0:
        raise ValueError(f"{name} has no bins: found array with 0 feature(s) (shape={tuple(t.shape)}) while a "
                         "minimum of 1 is required.")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} holds NaN or inf")
    if (t < 0).any():
        raise ValueError(f"Negative values in data passed to {name}: histograms must be non-negative")
    if (t > _MAX_BIN).any():  # the matrix passes run in float32: larger bins overflow to inf / NaN
        raise ValueError(f"{name} holds bins up to {float(t.max()):.3g}, above {_MAX_BIN:g}; histograms are "
                         "counts or frequencies")
    return t


_MAX_BIN = 1e18


def bhattacharyya_distance(X: Any, Y: Any, blocks: Blocks = None) -> np.ndarray | torch.Tensor:
    """Bhattacharyya distance between every row of ``X`` and every row of ``Y`` (eq. 23).

    For one histogram block the distance is the one of OpenCV's ``HISTCMP_BHATTACHARYYA``::

        d(p, q) = sqrt(1 - sum_i sqrt(p_i q_i) / sqrt(sum_i p_i * sum_i q_i))

    that is, the Hellinger form ``sqrt(1 - BC)`` of the Bhattacharyya coefficient ``BC`` of the
    normalized histograms. It is 0 for identical histograms, 1 for disjoint ones, symmetric,
    and (unlike ``-ln BC``) bounded, so that one empty bin overlap cannot dominate a vote.

    With ``blocks`` (for example the HSV and LBP parts of a concatenated feature vector, each
    normalized on its own), the distance is the **mean** of the per-block distances, so it stays
    in ``[0, 1]`` and every block weighs the same whatever its number of bins. Without ``blocks``
    the whole row is one histogram (normalized by its total, so unnormalized rows are fine).

    The coefficients are ``sqrt(X) @ sqrt(Y).T`` per block: one matrix product, no loop over
    rows. ``1 - BC`` is clamped at 0 before the square root, so rounding cannot give NaN.

    Args:
        X: ``(n, B)`` or ``(B,)`` non-negative histograms.
        Y: ``(m, B)`` or ``(B,)`` non-negative histograms.
        blocks: ``None``, or the blocks of the bins as slices, ``(start, stop)`` pairs, sizes
            (consecutive from bin 0), or a mapping name -> slice (``SuperpixelFeatures.block_slices``).

    Returns:
        ``(n, m)`` distances: for a tensor ``X`` a float32 tensor, with the square roots and
        masses prepared in float64 and the matrix passes in float32 (what ``BhattacharyyaKNN``
        uses: 2-3x cheaper; within 1e-4 of the float64 values away from identical rows, and
        within 3e-4 of 0 for identical rows, where the square root magnifies float32
        rounding); else a float64 array.

    Raises:
        ValueError: on mismatched bin counts, NaN/inf or negative bins, a row with no mass in a
            block, or blocks outside the bins.
    """
    as_tensor = isinstance(X, torch.Tensor)
    p, q = _as_histograms(X, "X"), _as_histograms(Y, "Y")
    if p.shape[1] != q.shape[1]:
        raise ValueError(f"X has {p.shape[1]} bins but Y has {q.shape[1]}")
    slices = _block_slices(blocks, p.shape[1])
    sp, sq = _sqrt_blocks(p, slices, "X"), _sqrt_blocks(q, slices, "Y")
    if as_tensor:  # the matrix passes in float32, as BhattacharyyaKNN queries (2-3x cheaper)
        return _distance_from_blocks(_as_float32(sp), _as_float32(sq))
    return _distance_from_blocks(sp, sq).numpy()


class _SqrtBlock(NamedTuple):
    """One histogram block of a set of rows, prepared for Bhattacharyya coefficients."""

    root: torch.Tensor  # (n, b) float64 sqrt of the bins (divided by sqrt(mass) when ``unit``)
    mass: torch.Tensor  # (n,) float64 sum of the bins
    unit: bool = False  # every row's mass is 1 to 1e-6 and ``root`` is normalised


def _sqrt_blocks(h: torch.Tensor, slices: list[slice], name: str) -> list[_SqrtBlock]:
    """Per block, the square roots and masses of ``h`` ``(n, B)`` float64 (a row with no mass raises).

    Split from :func:`_distance_from_blocks` so that a classifier prepares its references once
    at ``fit`` instead of on every query.
    """
    out = []
    for s in slices:
        hb = h[:, s]
        mass = hb.sum(1)
        if (mass <= 0).any():
            raise ValueError(f"a row of {name} has no mass in bins [{s.start}, {s.stop})")
        if bool(((mass - 1.0).abs() <= _UNIT_MASS_TOL).all()):
            # normalised histograms (the usual case): fold 1 / sqrt(mass) into the roots once, so
            # the (n, m) normalisation passes of every query disappear
            out.append(_SqrtBlock(hb.sqrt().div_(mass.sqrt()[:, None]), mass, True))
        else:
            out.append(_SqrtBlock(hb.sqrt(), mass))
    return out


_UNIT_MASS_TOL = 1e-6


def _as_float32(blocks: list[_SqrtBlock]) -> list[_SqrtBlock]:
    """The same blocks with float32 roots and masses (prepared in float64, so the unit-mass test and
    the square roots are exact before the rounding)."""
    return [_SqrtBlock(b.root.to(torch.float32), b.mass.to(torch.float32), b.unit) for b in blocks]


class _Scratch(threading.local):
    """Per thread, the storage of the two ``(n, m)`` matrices a kNN query computes its distances in,
    kept between queries and grown as needed, up to :data:`SCRATCH_MAX_ELEMENTS`; a larger query
    (a benchmark's whole block at once) gets matrices of its own, not kept. A fresh matrix of a few
    MB is mapped in anew by the kernel, page by page, whenever the allocator has given its pages
    back: one query of the 100 s memory in a fresh process took 960 page faults and 9.7-10.2 ms
    with fresh matrices, none and 5.9-6.3 ms with the scratch (docs/onboard.md, "Pages faulted
    in"; in the loop the heap mostly kept those pages already)."""

    def __init__(self) -> None:
        self.storage: dict[torch.dtype, torch.Tensor] = {}

    def matrices(self, n: int, m: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
        if 2 * n * m > SCRATCH_MAX_ELEMENTS:
            return torch.empty(n, m, dtype=dtype), torch.empty(n, m, dtype=dtype)
        flat = self.storage.get(dtype)
        if flat is None or flat.numel() < 2 * n * m:
            flat = self.storage[dtype] = torch.empty(2 * n * m, dtype=dtype)
        return flat[:n * m].view(n, m), flat[n * m:2 * n * m].view(n, m)


#: the most elements a thread's kNN scratch keeps (32 MB of float32: the onboard queries need 4 MB)
SCRATCH_MAX_ELEMENTS = 8 << 20


_SCRATCH = _Scratch()


def _distance_from_blocks(p: list[_SqrtBlock], q: list[_SqrtBlock], scratch: bool = False) -> torch.Tensor:
    """``(n, m)`` mean over blocks of ``sqrt(1 - BC)`` (see :func:`bhattacharyya_distance`), in the
    dtype of the blocks' roots. With ``scratch`` the result lies in this thread's scratch storage
    (:class:`_Scratch`), valid until this thread's next scratch query: for a caller that only
    reduces it (a kNN query's ``topk``).

    The ``(n, m)`` element-wise steps run in place and fused where torch has the fused operation
    (``addcdiv`` gives ``1 - bc / norm`` in one pass): on one thread each pass over the matrix
    cost more than the matrix product. Every step is the same IEEE operation as the plain
    expression ``sqrt(clamp(1 - (sp @ sq.T) / sqrt(mp mq), 0))`` summed over blocks, so the
    distances are bit for bit those of that expression (tested against it). Blocks whose rows
    all have unit mass on both sides (normalised histograms) carry roots already divided by
    ``sqrt(mass)`` and skip the normalisation's three passes: equal to the expression to
    rounding (relative 1e-12; near-identical rows, where the square root magnifies a 1e-16
    rounding of ``BC``, within 1e-7 of 0; tested).
    """
    assert p and q, "no blocks"
    n, m = p[0].root.shape[0], q[0].root.shape[0]
    first, other = _SCRATCH.matrices(n, m, p[0].root.dtype) if scratch else (None, None)
    total: torch.Tensor | None = None
    for pb, qb in zip(p, q):  # a handful of blocks; each one is a single matrix product
        out = first if total is None else other
        if pb.unit and qb.unit:
            bc = torch.mm(pb.root, qb.root.T, out=out) if out is not None else pb.root @ qb.root.T
            bc.neg_().add_(1.0)  # 1 - BC
        else:
            pr = pb.root if not pb.unit else pb.root * pb.mass.sqrt()[:, None]
            qr = qb.root if not qb.unit else qb.root * qb.mass.sqrt()[:, None]
            bc = torch.mm(pr, qr.T, out=out) if out is not None else pr @ qr.T
            norm = torch.outer(pb.mass, qb.mass).sqrt_()
            torch.addcdiv(torch.ones((), dtype=bc.dtype), bc, norm, value=-1.0, out=bc)  # 1 - BC
        block = bc.clamp_min_(0.0).sqrt_()
        total = block if total is None else total.add_(block)
    assert total is not None
    return total.div_(len(p))


class BhattacharyyaKNN(TraversabilityClassifier):
    """k-nearest-neighbour traversability classifier on the Bhattacharyya distance.

    The references are either one histogram per cluster (``representation="mean"``: the mean of
    the histograms of the cluster's member samples, still normalized per block since each member
    is) or the member samples themselves (``representation="members"``: more references, a finer
    decision boundary, cost linear in the number of samples held). Either way a reference carries
    its **cluster's** label from eq. 22, not the sample's own, so that a cluster's majority
    corrects the odd mislabelled footprint sample.

    ``p(traversable)`` of a query is the vote of its ``k`` nearest references: the fraction that
    are traversable (``weights="uniform"``) or the same weighted by ``1 / (d + eps)``
    (``weights="distance"``). When fewer than ``k`` references exist all of them vote. Clusters
    of unknown label (no sample) are not references.

    ``prior_weight = a > 0`` adds a symmetric pseudo-vote (a Beta(a/2, a/2) prior on the vote):
    ``p = (sum_i w_i y_i + a / 2) / (sum_i w_i + a)``. With distance weights a query far from every
    reference (small weights) is pulled towards 0.5, "unknown", while a close match keeps its
    neighbours' verdict. This breaks the ties of a plain vote (every query whose k neighbours agree
    gets exactly 1 or 0), which a ROC curve needs, and ranks unfamiliar terrain below familiar
    traversable terrain. ``a = 0`` (the default) is the plain kNN vote of the paper.

    Args:
        k: number of neighbours, ``>= 1``. With the mean representation the paper's setting is
            small (a handful of clusters); 3 is this library's default (the onboard learners
            pass ``learner.k``).
        representation: ``"mean"`` (this library's default, the paper's) or ``"members"``.
        weights: ``"uniform"`` or ``"distance"``.
        blocks: histogram blocks passed to :func:`bhattacharyya_distance`.
        threshold: eq. 22's non-traversable share for cluster labels.
        prior_weight: pseudo-vote weight ``a >= 0`` (see above); 0 = plain vote.
        eps: added to distances for ``weights="distance"``.

    Attributes (after ``fit``):
        classes_: ``[0, 1]`` (non-traversable, traversable), the columns of ``predict_proba``.
        n_features_in_: ``B``, the bins of a histogram.
        references_: ``(R, B)`` float32 reference histograms.
        reference_labels_: ``(R,)`` int64 labels (1/0) of the references.
        cluster_labels_: :class:`ClusterLabels` when fitted from samples with clusters, else None.

    Example:
        >>> clf = BhattacharyyaKNN(k=3).fit(sample_hist, sample_labels, clusters=cluster_ids)
        >>> p = inbc.p_traversable(clf, new_hist)   # (n,) p(traversable); predict_proba is (n, 2)
    """

    def __init__(
        self,
        k: int = 3,
        representation: str = "mean",
        weights: str = "uniform",
        blocks: Blocks = None,
        threshold: float = 0.5,
        prior_weight: float = 0.0,
        eps: float = 1e-6,
    ) -> None:
        self.k = k
        self.representation = representation
        self.weights = weights
        self.blocks = blocks
        self.threshold = threshold
        self.prior_weight = prior_weight
        self.eps = eps

    def _check_params(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ValueError(f"k must be an integer >= 1, got {self.k!r}")
        if self.representation not in ("mean", "members"):
            raise ValueError(f"representation must be 'mean' or 'members', got {self.representation!r}")
        if self.weights not in ("uniform", "distance"):
            raise ValueError(f"weights must be 'uniform' or 'distance', got {self.weights!r}")
        if not (np.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise ValueError(f"prior_weight must be a finite number >= 0, got {self.prior_weight!r}")
        if not (np.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f"eps must be > 0, got {self.eps!r}")

    def fit(self, X: Any, y: Any, clusters: Any = None) -> BhattacharyyaKNN:
        """Fit on labelled histograms.

        Args:
            X: ``(N, B)`` histograms: the samples (when ``clusters`` is given) or the references
                themselves (one per cluster, already representative).
            y: ``(N,)`` labels, 1 traversable / 0 non-traversable (-1 allowed only without
                ``clusters``, marking a reference to skip).
            clusters: optional ``(N,)`` cluster index of each sample (INBC's ``labels_``).

        Returns:
            self.

        Raises:
            ValueError: bad parameters, shapes, histograms or labels; the fitted state is untouched.
        """
        self._check_params()
        hist = _as_histograms(X, "X")
        if clusters is None:
            labels = check_labels(y, hist.shape[0], (TRAVERSABLE, NON_TRAVERSABLE, UNKNOWN),
                                  "y must be 1 (traversable), 0 (non-traversable) or -1 (unknown)")
        else:
            labels = check_labels(y, hist.shape[0], (TRAVERSABLE, NON_TRAVERSABLE),
                                  "y must be 1 (traversable) or 0 (non-traversable) when clusters are given")
        _block_slices(self.blocks, hist.shape[1])  # validate blocks against the bins now
        info: ClusterLabels | None = None
        if clusters is None:
            keep = labels != UNKNOWN
            refs, ref_labels = hist[torch.from_numpy(keep)], labels[keep].astype(np.int64)
        else:
            cl = _as_numpy(clusters, "clusters")
            if cl.ndim != 1 or cl.shape[0] != hist.shape[0]:
                raise ValueError(f"clusters must have shape ({hist.shape[0]},) to match X, got {cl.shape}")
            info = cluster_labels(cl, labels, threshold=self.threshold)
            cl = cl.astype(np.int64)
            if self.representation == "mean":
                sums = torch.zeros(len(info.counts), hist.shape[1], dtype=torch.float64)
                sums.index_add_(0, torch.from_numpy(cl), hist)
                has = info.counts > 0
                refs = sums[torch.from_numpy(has)] / torch.from_numpy(info.counts[has]).to(torch.float64)[:, None]
                ref_labels = info.labels[has]
            else:
                refs, ref_labels = hist, info.labels[cl]
        if refs.shape[0] == 0:
            raise ValueError("no labelled reference to fit on")
        references = refs.to(torch.float32)
        prepared = _prepare_references(references, _block_slices(self.blocks, hist.shape[1]))
        self.references_ = references
        self.reference_labels_ = np.asarray(ref_labels, dtype=np.int64)
        self.cluster_labels_ = info
        self.classes_ = CLASSES.copy()
        self.n_features_in_ = hist.shape[1]
        self._prepared = prepared  # the references' sqrt blocks, kept between queries
        return self

    @classmethod
    def from_inbc(
        cls,
        model: Any,
        X: Any,
        y: Any,
        ids: Any = None,
        **params: Any,
    ) -> BhattacharyyaKNN:
        """Fit on the samples an INBC model holds, grouped by its current clusters.

        INBC usually clusters a projection of the histograms, so the histograms themselves come
        from the caller, aligned with ``ids`` (default: ``model.point_ids_``, in that order).

        Args:
            model: a fitted ``inbc.INBC`` (uses ``point_ids_`` and ``labels_``).
            X: ``(N, B)`` histograms of the samples with ids ``ids``.
            y: ``(N,)`` sample labels, 1 traversable / 0 non-traversable.
            ids: ``(N,)`` INBC point ids of those samples; every one must be held by the model.
            **params: constructor parameters (``k``, ``representation``, ...).

        Raises:
            ValueError: when an id is not held by the model, or on shape mismatches.
        """
        held = np.asarray(model.point_ids_, dtype=np.int64)
        cluster_of_held = np.asarray(model.labels_, dtype=np.int64)
        ids = held if ids is None else _as_numpy(ids, "ids").astype(np.int64)
        order = np.argsort(held, kind="stable")
        pos = np.searchsorted(held[order], ids)
        pos = np.clip(pos, 0, max(len(held) - 1, 0))
        if len(held) == 0 or not np.array_equal(held[order][pos], ids):
            raise ValueError("some ids are not held by the INBC model (removed, or never added)")
        return cls(**params).fit(X, y, clusters=cluster_of_held[order][pos])

    def kneighbors(self, X: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """Distances ``(n, k')`` and indices ``(n, k')`` of the nearest references of the rows of
        ``X (n, B)``, ``k' = min(k, R)``."""
        check_is_fitted(self, "references_")
        self._check_params()
        q = _as_histograms(X, "X")
        if q.shape[1] != self.n_features_in_:
            raise ValueError(f"X has {q.shape[1]} features, but BhattacharyyaKNN is expecting "
                             f"{self.n_features_in_} features as input (histogram bins)")
        slices = _block_slices(self.blocks, self.n_features_in_)
        # as bhattacharyya_distance(q as float32, references_, blocks), float32 matrix passes
        # included, with the references' square roots kept between queries (they change in fit)
        query = _as_float32(_sqrt_blocks(q.to(torch.float32).to(torch.float64), slices, "X"))
        d = _distance_from_blocks(query, self._reference_blocks(slices), scratch=True)
        k = min(int(self.k), d.shape[1])
        return torch.topk(d, k, dim=1, largest=False)  # new tensors: the scratch is free again

    def _reference_blocks(self, slices: list[slice]) -> list[_SqrtBlock]:
        """The references' sqrt blocks, made again only when ``references_`` is another tensor
        or the blocks changed since ``fit`` prepared them; ``references_`` itself is read-only."""
        cached = getattr(self, "_prepared", None)
        if cached is None or cached[0] is not self.references_ or cached[1] != _bounds(slices):
            cached = self._prepared = _prepare_references(self.references_, slices)
        return cached[2]

    def _p_traversable(self, X: Any) -> np.ndarray:
        """``(n,)`` float64 in ``[0, 1]``: the (weighted, pseudo-voted) vote of the nearest references."""
        dist, idx = self.kneighbors(X)
        votes = torch.from_numpy(self.reference_labels_ == TRAVERSABLE).to(torch.float64)[idx]
        if self.weights == "uniform":
            w = torch.ones_like(votes)
        else:
            w = 1.0 / (dist.to(torch.float64) + self.eps)
        a = float(self.prior_weight)
        return (((w * votes).sum(1) + 0.5 * a) / (w.sum(1) + a)).numpy()


def _bounds(slices: list[slice]) -> tuple[tuple[int, int], ...]:
    return tuple((s.start, s.stop) for s in slices)


def _prepare_references(references: torch.Tensor, slices: list[slice]) -> tuple:
    """``(references, bounds, float32 sqrt blocks)``: what a query needs of the references."""
    blocks = _as_float32(_sqrt_blocks(references.to(torch.float64), slices, "the references"))
    return references, _bounds(slices), blocks
