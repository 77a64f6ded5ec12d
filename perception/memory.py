"""A time-bounded memory of labelled samples: what the learner should know, and what to forget.

The paper keeps the samples of the last T seconds (it reports 5 s and 100 s) and forgets older
ones. ``MemoryWindow`` stores each sample under a key (the caller's, e.g. the learner's point id,
or one it hands out) and, on ``expire(now)``, removes the samples older than ``now - horizon_s``
and returns their keys so that the learner can forget the same points.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

TRAVERSABLE = 1
NON_TRAVERSABLE = 0


@dataclass(frozen=True, slots=True, eq=False)
class LabelledSample:
    """One superpixel's feature with its self-supervised label.

    ``feature`` ``(D,)``; ``label`` 1 traversable, 0 non-traversable; ``t`` the capture time of the
    frame the feature came from (host monotonic seconds); ``frame_id`` that frame's id.
    """

    feature: np.ndarray
    label: int
    t: float
    frame_id: int
    segment: int = -1  # superpixel id within the frame (-1 when unknown)


class MemoryWindow:
    """Keeps the labelled samples whose time lies within the last ``horizon_s`` seconds.

    Samples may be added out of time order (event labels arrive after the frames they label).
    Views (``features`` ``(N, D)``, ``labels``, ``times``, ``keys``, ``frame_ids`` ``(N,)``) are
    read-only copies in insertion order.
    """

    def __init__(self, horizon_s: float) -> None:
        if not (np.isfinite(horizon_s) and horizon_s > 0):
            raise ValueError(f"horizon_s must be a positive number of seconds, got {horizon_s!r}")
        self.horizon_s = float(horizon_s)
        self._features = np.zeros((0, 0), np.float64)
        self._labels = np.zeros(0, np.int8)
        self._times = np.zeros(0, np.float64)
        self._keys = np.zeros(0, np.int64)
        self._frames = np.zeros(0, np.int64)
        self._next_key = 0

    def __len__(self) -> int:
        return len(self._keys)

    @property
    def dim(self) -> int | None:
        """Feature dimension, fixed by the first sample (``None`` before it)."""
        return self._features.shape[1] if self._features.shape[1] else None

    def add(self, samples: Sequence[LabelledSample], keys: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """Store ``samples``; returns their ``(n,)`` int64 keys (new ones when ``keys`` is None).

        Raises ``ValueError`` (and stores nothing) on a wrong label, a non-finite time or
        feature, a feature of another dimension, or a key already in the window.
        """
        samples = list(samples)
        if not samples:
            return np.zeros(0, np.int64)
        if len({np.asarray(s.feature).size for s in samples}) != 1:
            raise ValueError("samples: features of different dimensions in one batch")
        features = np.stack([np.asarray(s.feature, dtype=np.float64).reshape(-1) for s in samples])
        if self.dim is not None and features.shape[1] != self.dim:
            raise ValueError(f"samples: feature dimension {features.shape[1]} != the window's {self.dim}")
        if not np.all(np.isfinite(features)):
            raise ValueError("samples: feature contains NaN or inf")
        labels = np.array([s.label for s in samples])
        if not np.all(np.isin(labels, (TRAVERSABLE, NON_TRAVERSABLE))):
            raise ValueError(
                f"samples: label must be 1 (traversable) or 0 (non-traversable), got {sorted(set(labels.tolist()))}"
            )
        times = np.array([s.t for s in samples], dtype=np.float64)
        if not np.all(np.isfinite(times)):
            raise ValueError("samples: t must be finite")
        if keys is None:
            new_keys = np.arange(self._next_key, self._next_key + len(samples), dtype=np.int64)
        else:
            new_keys = np.asarray(keys, dtype=np.int64).reshape(-1)
            if len(new_keys) != len(samples):
                raise ValueError(f"keys: {len(new_keys)} keys for {len(samples)} samples")
            if len(np.unique(new_keys)) != len(new_keys) or np.isin(new_keys, self._keys).any():
                raise ValueError("keys: duplicate key (each stored sample needs its own key)")
        if self.dim is None:
            self._features = np.zeros((0, features.shape[1]))
        self._features = np.vstack([self._features, features])
        self._labels = np.concatenate([self._labels, labels.astype(np.int8)])
        self._times = np.concatenate([self._times, times])
        self._keys = np.concatenate([self._keys, new_keys])
        self._frames = np.concatenate([self._frames, np.array([s.frame_id for s in samples], np.int64)])
        self._next_key = max(self._next_key, int(new_keys.max()) + 1)
        return new_keys.copy()

    def expire(self, now: float) -> np.ndarray:
        """Remove the samples with ``t < now - horizon_s``; returns their keys ``(k,)`` int64."""
        old = self._times < now - self.horizon_s
        return self._remove(old)

    def remove(self, keys: Sequence[int]) -> np.ndarray:
        """Remove the samples under ``keys`` (unknown keys are ignored); returns the removed keys."""
        return self._remove(np.isin(self._keys, np.asarray(keys, dtype=np.int64)))

    def _remove(self, drop: np.ndarray) -> np.ndarray:
        gone = self._keys[drop]
        if len(gone):
            keep = ~drop
            self._features = self._features[keep]
            self._labels = self._labels[keep]
            self._times = self._times[keep]
            self._keys = self._keys[keep]
            self._frames = self._frames[keep]
        return gone

    @staticmethod
    def _view(array: np.ndarray) -> np.ndarray:
        # a read-only view, not a copy: add and remove always bind new arrays and never write into
        # the old ones, so a view handed out stays a snapshot (copying cost 12-17 MB per frame
        # for a 100 s memory)
        view = array.view()
        view.flags.writeable = False
        return view

    @property
    def features(self) -> np.ndarray:
        return self._view(self._features)

    @property
    def labels(self) -> np.ndarray:
        return self._view(self._labels)

    @property
    def times(self) -> np.ndarray:
        return self._view(self._times)

    @property
    def keys(self) -> np.ndarray:
        return self._view(self._keys)

    @property
    def frame_ids(self) -> np.ndarray:
        return self._view(self._frames)


def select_references(feats: np.ndarray, labels: np.ndarray, keys: np.ndarray, capped: bool,
                      max_references: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The held samples a classifier learns from: all, or (``capped`` and over
    ``max_references``) evenly spaced ones of each label (deterministic), the non-traversable
    ones, rarer and worth more, all of them up to half the budget."""
    if capped and len(keys) > max_references:
        pick = np.zeros(len(keys), bool)
        neg, pos = np.flatnonzero(labels == 0), np.flatnonzero(labels != 0)
        n_neg = min(len(neg), max_references // 2)
        for rows, n in ((neg, n_neg), (pos, max_references - n_neg)):
            if len(rows) and n > 0:
                pick[rows[np.linspace(0, len(rows) - 1, min(n, len(rows))).astype(np.int64)]] = True
        return feats[pick], labels[pick], keys[pick]
    return np.array(feats), labels, keys  # a writable copy for torch.from_numpy
