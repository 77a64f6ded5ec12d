"""INBC state dicts (tensors only, so safetensors can hold them) and all-or-nothing batches.

Layout: ``config.<name>`` for every hyperparameter of the estimator's constraint declaration but
``device`` (floats as float64, integers as int64, options as their index in the declared tuple,
``nu0=None`` as -1); ``state.<counter>`` for the counters of :data:`inbc.engine.COUNTERS` and
``state.d``, ``state.n_clusters``; ``points.x (N, d)``, ``points.id (N,)``, ``points.label (N,)``;
``cluster.<column> (K, ...)`` for each column of :data:`inbc.table.FIELDS`; ``prior.mu0 (d,)``,
``prior.psi0 (d, d)``.

Older files are read too: a ``state.counters`` vector (``d, K, next_id, seen, changes, frozen,
rand_calls, n_held, cursor[, since_consolidation, sweep_due]``); without ``config.covariance_type``
the model is ``"full"`` and without ``config.consolidate`` it does not consolidate (what those
files meant); a hyperparameter added later takes the estimator's default; ``config.seed`` is
read as ``config.random_state``.

Loading checks every shape, count and value against the stored configuration and counters
*before* allocating anything, so a forged count is refused without using its memory.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, Literal

import numpy as np
import torch

from inbc.engine import COUNTERS, Engine
from inbc.params import Interval, Options, validate_params
from inbc.table import DIAG_FIELDS, FIELDS, field_shape

LEGACY_COUNTERS = ("d", "n_clusters", "next_id", "seen", "changes", "frozen", "rand_calls", "n_held", "cursor",
                   "since_consolidation", "sweep_due")
# what a file written before these options existed meant
LEGACY_DEFAULTS = {"covariance_type": "full", "consolidate": 0.0}
ADDED_LATER = ("consolidate_tries",)  # absent from older files: the estimator's default
RENAMED = {"random_state": "seed"}  # a hyperparameter's name in older files
NEG_INF_COLUMNS = ("lml_diag", "logw_full", "logw_diag")  # columns where -inf is a valid value
MAX_DIM = 1 << 16  # a bound on d checked before anything is allocated


def state_dict(
    params: Mapping[str, Any], constraints: Mapping[str, Any], eng: Engine | None
) -> dict[str, torch.Tensor]:
    """The state dict of a model with hyperparameters ``params`` and fitted state ``eng`` (None: none)."""
    sd = {f"config.{k}": _encode(constraints[k], v) for k, v in params.items() if k != "device"}
    counters = {"d": 0, "n_clusters": 0, **{c: 0 for c in COUNTERS}}
    if eng is not None:
        counters.update(eng.counters(), d=eng.d, n_clusters=eng.table.K)
    sd.update({f"state.{k}": torch.tensor(int(v), dtype=torch.int64) for k, v in counters.items()})
    if eng is None:
        return sd
    alive = eng.store.alive()
    sd["points.x"] = eng.store.X[torch.from_numpy(alive).to(eng.store.device)].cpu().contiguous()
    sd["points.id"] = torch.from_numpy(eng.store.pid[alive].copy())
    sd["points.label"] = torch.from_numpy(eng.store.lab[alive].copy())
    for name, t in eng.table.ct.items():
        t = t[: eng.table.K].clone()
        if name in NEG_INF_COLUMNS:  # log weights of zero (a dormant or absent model): a mask, so files stay finite
            neg = t == -math.inf
            t[neg] = 0.0
            sd[f"cluster.{name}.is_neg_inf"] = neg
        sd[f"cluster.{name}"] = t
    sd["prior.mu0"] = torch.from_numpy(eng.post.prior.mu0.copy())
    sd["prior.psi0"] = torch.from_numpy(eng.post.prior.psi0.copy())
    return sd


def _encode(constraint: Any, value: Any) -> torch.Tensor:
    if isinstance(constraint, Options):
        return torch.tensor(constraint.index(value), dtype=torch.int64)
    if constraint.kind is float:
        return torch.tensor(-1.0 if value is None else value, dtype=torch.float64)
    return torch.tensor(value, dtype=torch.int64)


def _decode(name: str, constraint: Any, t: torch.Tensor) -> Any:
    if not isinstance(t, torch.Tensor) or t.numel() != 1:
        raise ValueError(f"config.{name} must be one number")
    v = t.item()
    if isinstance(constraint, Options):
        if v != int(v) or not 0 <= int(v) < len(constraint.values):
            raise ValueError(f"config.{name} = {v} is not an index of {constraint.values}")
        return constraint.values[int(v)]
    if isinstance(constraint, Interval) and constraint.none_ok and v < 0:
        return None
    return v


def config_from(sd: Mapping[str, torch.Tensor], constraints: Mapping[str, Any], defaults: Mapping[str, Any]) -> dict:
    """Hyperparameters stored in ``sd``, validated by ``constraints``."""
    params = {}
    for name, constraint in constraints.items():
        if name == "device":
            continue
        key = f"config.{name}"
        if key not in sd and f"config.{RENAMED.get(name)}" in sd:
            key = f"config.{RENAMED[name]}"
        if key in sd:
            params[name] = _decode(name, constraint, sd[key])
        elif name in LEGACY_DEFAULTS:
            params[name] = LEGACY_DEFAULTS[name]
        elif name in ADDED_LATER:
            params[name] = defaults[name]
        else:
            raise KeyError(key)
    return validate_params(params, constraints)


def _counters(sd: Mapping[str, torch.Tensor]) -> dict[str, int]:
    """The counters by name (``state.<name>``, or an older file's ``state.counters`` vector)."""
    names = ("d", "n_clusters") + COUNTERS
    if "state.counters" in sd and "state.d" not in sd:
        vec = sd["state.counters"]
        if vec.ndim != 1 or not 9 <= vec.numel() <= len(LEGACY_COUNTERS) or vec.dtype.is_floating_point:
            raise ValueError(f"state.counters has shape {tuple(vec.shape)} and dtype {vec.dtype}")
        legacy = dict(zip(LEGACY_COUNTERS, vec.tolist()))
        out = {n: int(legacy.get(n, 0)) for n in names}
    else:
        out = {n: _counter(sd, n) for n in names}
    if any(v < 0 for v in out.values()):
        raise ValueError(f"negative counter {min(out, key=out.__getitem__)}")
    return out


def _counter(sd: Mapping[str, torch.Tensor], name: str) -> int:
    key = f"state.{name}"
    if key not in sd:
        if name in ("n_splits", "n_merges"):  # added later: absent from older files
            return 0
        raise KeyError(key)
    t = sd[key]
    if t.numel() != 1 or t.dtype.is_floating_point:
        raise ValueError(f"{key} must be one integer")
    return int(t.item())


def _expect(sd: Mapping[str, torch.Tensor], key: str, shape: tuple[int, ...], floating: bool,
            allow_neg_inf: bool = False) -> torch.Tensor:
    if key not in sd:
        raise KeyError(key)
    t = sd[key]
    if not isinstance(t, torch.Tensor) or tuple(t.shape) != shape:
        got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
        raise ValueError(f"state dict is inconsistent: {key} has shape {got}, expected {shape}")
    if t.dtype.is_floating_point != floating or t.dtype.is_complex:
        raise ValueError(f"state dict is inconsistent: {key} has dtype {t.dtype}")
    if floating and not bool((torch.isfinite(t) | ((t == -math.inf) & allow_neg_inf)).all()):
        raise ValueError(f"{key} holds non-finite values")
    return t


def check_state(sd: Mapping[str, torch.Tensor], c: Mapping[str, int], covariance_type: str) -> None:
    """Shapes, dtypes, finiteness and consistency of the arrays of ``sd`` with its counters ``c``,
    without allocating anything of the sizes they claim."""
    d, K = c["d"], c["n_clusters"]
    if d > MAX_DIM:
        raise ValueError(f"state.d = {d} exceeds {MAX_DIM}")
    if "points.x" not in sd:
        raise KeyError("points.x")
    N = sd["points.x"].shape[0] if sd["points.x"].ndim == 2 else -1
    if N != c["n_held"]:
        raise ValueError(f"state dict is inconsistent: points.x holds {N} points, state.n_held says {c['n_held']}")
    if K > N or (N and not K):
        raise ValueError(f"state dict is inconsistent: {K} clusters for {N} points")
    _expect(sd, "points.x", (N, d), True)
    ids = _expect(sd, "points.id", (N,), False)
    labels = _expect(sd, "points.label", (N,), False)
    for name in FIELDS:
        key = f"cluster.{name}"
        if name in DIAG_FIELDS and key not in sd and covariance_type == "full":
            continue  # a file from before covariance_type: its "full" model never reads them
        floating = FIELDS[name][1].is_floating_point
        if name in NEG_INF_COLUMNS and f"{key}.is_neg_inf" not in sd:  # an older state dict: -inf in place
            _expect(sd, key, (K,), floating, allow_neg_inf=True)
        else:
            _expect(sd, key, (K,) + field_shape(name, d), floating)
        if name in NEG_INF_COLUMNS and f"{key}.is_neg_inf" in sd:
            m = sd[f"{key}.is_neg_inf"]
            if not isinstance(m, torch.Tensor) or m.dtype != torch.bool or tuple(m.shape) != (K,):
                raise ValueError(f"state dict is inconsistent: {key}.is_neg_inf must be a ({K},) bool mask")
    _expect(sd, "prior.mu0", (d,), True)
    _expect(sd, "prior.psi0", (d, d), True)
    if N:
        if int(labels.min()) < 0 or int(labels.max()) >= K:
            raise ValueError(f"state dict is inconsistent: points.label outside 0..{K - 1}")
        if bool((ids[1:] <= ids[:-1]).any()) or int(ids.min()) < 0 or int(ids.max()) >= c["next_id"]:
            raise ValueError("state dict is inconsistent: points.id must increase and lie below state.next_id")
        counts = torch.bincount(labels, minlength=K).to(torch.float64)
        if not torch.equal(counts, sd["cluster.n"].to(torch.float64)):
            raise ValueError("state dict is inconsistent: cluster.n does not count points.label")


def load_state_dict(
    sd: Mapping[str, torch.Tensor],
    constraints: Mapping[str, Any],
    defaults: Mapping[str, Any],
    device: torch.device,
    make_engine: Callable[[dict, int], Engine],
) -> tuple[dict[str, Any], Engine | None]:
    """Hyperparameters and fitted state (None: the model held no data) of a state dict, or one
    ``ValueError`` naming the key and the problem; ``defaults`` fill hyperparameters added later."""
    try:
        params = config_from(sd, constraints, defaults)
        params["device"] = device
        c = _counters(sd)
        if not c["d"]:
            return params, None
        check_state(sd, c, params["covariance_type"])
        eng = make_engine(params, c["d"])
        _fill(eng, sd, c)
    except KeyError as exc:
        raise ValueError(f"state dict lacks {exc.args[0]!r}") from None
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"state dict is inconsistent: prior.psi0 is not positive definite ({exc})") from None
    except (RuntimeError, IndexError, TypeError) as exc:
        raise ValueError(f"state dict is inconsistent: {exc}") from None
    return params, eng


def _fill(eng: Engine, sd: Mapping[str, torch.Tensor], c: Mapping[str, int]) -> None:
    x = sd["points.x"].to(torch.float64)
    eng.store.append(x.numpy(), sd["points.id"].numpy(), sd["points.label"].numpy())
    K = c["n_clusters"]
    eng.table.reserve(max(8, K))
    for name in FIELDS:
        key = f"cluster.{name}"
        if key in sd:
            eng.table.ct[name][:K] = sd[key]
        if f"{key}.is_neg_inf" in sd:
            eng.table.ct[name][:K][sd[f"{key}.is_neg_inf"]] = -math.inf
    eng.table.K = K
    for name in COUNTERS:
        setattr(eng, name, bool(c[name]) if name == "frozen" else int(c[name]))
    eng.set_prior(sd["prior.mu0"].numpy(), sd["prior.psi0"].numpy())


class Transaction:
    """``with Transaction(engine, "X"):`` runs a batch all or nothing: on an exception from the
    numerics, or statistics that end non-finite, the engine is put back as it was and one
    ``ValueError`` names the input."""

    _COLUMNS = ("scatter", "inv_psi", "logdet_psi", "mu_n", "lml")  # mean and pred_const follow from these
    _FAILURES = (np.linalg.LinAlgError, FloatingPointError, ValueError, OverflowError, ZeroDivisionError)

    def __init__(self, eng: Engine, name: str) -> None:
        self.eng, self.name = eng, name

    def __enter__(self) -> Transaction:
        eng = self.eng
        K = eng.table.K
        # numpy copies of the live rows: a batch of one point must not pay torch's per-op cost
        self._table = {k: v[:K].copy() for k, v in eng.table.cv.items()}
        self._K, self._nrows = K, eng.store.nrows
        self._labels = eng.store.labels.copy()
        self._counters = eng.counters()
        self._prior = eng.post.prior
        self._quiet = np.errstate(over="ignore", invalid="ignore")  # a failing batch is reported once, below
        self._quiet.__enter__()
        return self

    def __exit__(self, kind, exc, tb) -> Literal[False]:
        self._quiet.__exit__(None, None, None)
        if kind is None:
            if self._finite():
                return False
            why = "a cluster statistic would become non-finite"
        elif issubclass(kind, self._FAILURES):
            why = ("a scatter matrix would not be positive definite" if issubclass(kind, np.linalg.LinAlgError)
                   else f"the numerics failed ({exc})")
        else:
            return False
        self._rollback()
        raise ValueError(f"{self.name} refused, the model is unchanged: {why} "
                         "(values too large or too spread for float64?)") from None

    def _finite(self) -> bool:
        # one sum over the columns every statistic feeds: non-finite when any entry is (or when
        # it overflows, which only an already useless state can do); one reduction per column is
        # a fraction of a one-point batch's cost, an elementwise test of each column is not
        cv, K, p = self.eng.table.cv, self.eng.table.K, self.eng.post.prior
        total = sum(float(cv[c][:K].sum()) for c in self._COLUMNS)
        return math.isfinite(total + float(p.psi0.sum()) + p.ld0)

    def _rollback(self) -> None:
        eng = self.eng
        for k, v in self._table.items():
            eng.table.cv[k][: self._K] = v
        eng.table.K = self._K
        eng.store.nrows = self._nrows
        eng.store.lab[: self._nrows] = self._labels
        for k, count in self._counters.items():
            setattr(eng, k, bool(count) if k == "frozen" else count)
        eng.post.prior = self._prior
