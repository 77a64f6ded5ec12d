"""Self-supervised traversability on real off-road frames (YCOR), per environment: the settings,
the labels a robot could have, the learners and one evaluation (:func:`evaluate`). The command
that compares them is :mod:`bench.ycor_selfsupervised`.

Each block of neighbouring frames is one "environment" the robot enters knowing nothing. Frames are
taken in id order; for frame t the model (trained on frames t-W..t-1) classifies every superpixel
of frame t, then learns from frame t's training samples. Frame 0 of a block is only learned from.
Frames are at their native 1024x544 (features from the cache of :mod:`bench.ycor_clustering`:
SLIC, ruler 10, 10 iterations; default HSV + LBP features). Both splits run by default: ``tune``
(``ycor/tune/``, where the settings were chosen) and ``train`` (``ycor/train/``, the benchmark).

Training samples: only what a robot could have (:mod:`bench.ycor_labels`).
- Footprint (traversable, whatever the ground truth says): the superpixels with at least half
  their pixels in the trapezoid where the vehicle drives next (``bench.ycor_clustering.FOOTPRINT``),
  not centred in the fixed hood region (``bench.ycor_labels.HOOD``: geometry, not ground truth).
- Emulated bumper/slip events (non-traversable): per frame a zone of the vehicle's corridor at a
  sampled distance ahead of the footprint; the event fires when the zone is mostly obstacle or
  vegetation in the ground truth (the robot would hit it or spin), or by a coin at ``event_rate``
  (0.1) anyway, and then every superpixel centred in the zone is a negative, whatever its class.
  ``events="classes"`` is the earlier emulation (superpixels of chosen classes across a band), kept
  to show what it lent the robot.
- Driven through (traversable; ``driven``, off by default): in a frame with no event, the
  corridor between the event zones and the footprint (0.55-0.72 H), which the robot drives over
  without a bump or a slip, whatever its class (:func:`bench.ycor_labels.driven_through`).
- The horizon rule (non-traversable; ``horizon``, ``horizon_samples``): 30 superpixels per frame
  drawn among those centred above 0.25 H. With ``horizon_prior`` (0.01) the learner's p of every
  superpixel centred above that line is also multiplied by 0.01: the same geometry used at
  prediction time.

Learners (``Settings.learner``):
- ``"pu"`` (default): ``inbc.PULogistic``, a positive-unlabelled logistic regression on the
  Hellinger embedding of the histograms (colour, texture and the 2-bin image-row block of
  :mod:`perception.position`): the held samples, plus the near-field superpixels of the held frames
  that carry no label as unlabelled (``unlabelled_weight`` 0.5, ``pu_c`` 0.03).
- ``"density"``: INBC's own posterior predictives: the ratio of the traversable to the
  non-traversable mixture of its clusters' Student-t predictives, each cluster weighted by its
  share of the class's samples (:func:`class_density_log_ratio`), in INBC's projection.
- ``"knn"``: ``inbc.BhattacharyyaKNN.from_inbc`` on INBC's clusters of the held samples (INBC on
  ``FeatureProjector(8)`` projections; ``members`` references, ``k=10``, distance weights,
  pseudo-vote 5), and with ``representation="mean", k=3, prior_weight=0`` the paper's method.
Every learner's scores spread over each frame's look-alike superpixels (``spreading`` 0.99,
``spreading_weight`` 0.5, :mod:`perception.feature_spreading`: label spreading on the frame's
feature-space kNN graph, no labels), then are smoothed over the superpixel graph (``smoothing``
0.5, :mod:`perception.smoothing`).

Scoring (:mod:`bench.ycor_scoring`): one point per superpixel, void and puddle ignored; pooled ROC
AUC and TPR at 8 % FPR in three scopes, near field first (centroid at or below 0.5 H, sky
ignored), no sky, all. In the same run, on the same superpixels: the image-row baseline, the kNN
with oracle labels of the previous frame, and the supervised bounds of :mod:`bench.ycor_bounds`
(leave-one-block-out GBDT, trained on every near-field label or every label, with and without the
row). Also reported: how often each label source is right; the near field by class (grass, and
grass and low vegetation, left out: :mod:`bench.ycor_by_class`) and the classes under the
footprint samples; and the PU learner with a fleet prior (:mod:`bench.ycor_fleet`: a PU model of
the other split's robot labels, its log-odds mixed half and half with each environment's).

"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from bench.ycor_clustering import VOID, FrameSet, block_frames, frame_adjacency
from bench.ycor_labels import driven_through, event_samples, in_hood
from bench.ycor_scoring import (
    NEAR_FIELD_ROW,
    block_summary,
    image_row_baseline,
    per_block_metrics,
    scoped_metrics,
)

# Targets (reported, never asserted; issue 31's): near field, sky ignored, honest labels.
TARGET_NEAR_AUC = 0.90
TARGET_NEAR_TPR = 0.75
TARGET_AUC = 0.95  # whole frame
TARGET_LOWEST_BLOCK_AUC = 0.78  # near field
TARGET_TPR = 0.91  # the paper's TPR at 8 % FPR
SOURCES = ("footprint", "event (blocked)", "event (spurious)", "horizon", "driven through")


@dataclass(frozen=True)
class Settings:
    """One configuration of the emulated robot and its learner."""

    window: int = 3  # frames held in memory (3 chosen on tune's near field: docs/ycor-benchmarks.md)
    n_components: int = 8  # 0 = no projection (INBC on the raw histograms)
    k: int = 10
    representation: str = "members"  # "mean" | "members" | "samples" (ablation: no clusters)
    weights: str = "distance"
    prior_weight: float = 5.0  # BhattacharyyaKNN's pseudo-vote; 0 = the paper's plain vote
    event_rate: float = 0.1
    min_cover: float = 0.5
    alpha: float = 1.0
    supervision: str = "self"  # "self" (footprint + events + horizon) | "oracle" (reference: every labelled superpixel)
    horizon: float = 0.25  # superpixels centred above this fraction of the height are not ground (0 = no rule)
    horizon_samples: int = 30  # of them, learned per frame (drawn, seeded)
    position_bins: int = 2  # the image-row block (perception.position); 0 = colour and texture only
    smoothing: float = 0.5  # neighbours' share in perception.smoothing (3 steps); 0 = each superpixel alone
    events: str = "honest"  # "honest" (the zone in the path, whatever is in it) | "classes" (earlier: chosen classes)
    hood: str = "geometric"  # "geometric" (bench.ycor_labels.HOOD) | "gt" (earlier: void superpixels dropped)
    # "knn_pu" (the default, as onboard: the kNN's and the PU learner's log-odds, the kNN's weight set from
    # the ground by knn_weight_gain) | "pu" (inbc.PULogistic) | "knn" (BhattacharyyaKNN on INBC's clusters)
    # | "density" (INBC's predictives) | those of bench.ycor_cluster_pu
    learner: str = "knn_pu"
    pu_c: float = 0.03  # PULogistic's inverse L2 penalty (chosen on tune's near field: docs/ycor-benchmarks.md)
    unlabelled_weight: float = 0.5  # PULogistic: an unlabelled near-field superpixel against a negative
    horizon_prior: float = 0.01  # p is multiplied by this above the horizon line (1 = no prior)
    fleet_prior_weight: float = 0.0  # pu: share of a fleet prior's log-odds (bench.ycor_fleet; needs evaluate(prior=))
    # also the corridor ahead driven through with no event, traversable (bench.ycor_labels.driven_through)
    driven: bool = False
    # alpha of perception.feature_spreading over the frame's look-alike superpixels (0 = off; chosen on tune:
    # docs/ycor-benchmarks.md)
    spreading: float = 0.99
    spreading_k: int = 10  # neighbours of each superpixel in that graph
    spreading_weight: float = 0.5  # share of the spread seeds in the log-odds
    # learner "knn_pu": the kNN's share of the log-odds, the PU learner's the rest (with knn_weight_gain 0, or
    # while there is no unlabelled near field)
    knn_weight: float = 0.5
    # learner "knn_pu": > 0 sets the kNN's share per scored frame to this x the share of the unlabelled near
    # field that looks like the footprint (inbc.blend.adaptive_knn_weight, as learner.knn_weight_gain onboard;
    # 3 chosen on tune: docs/ycor-benchmarks.md, "The kNN's weight from the ground")
    knn_weight_gain: float = 3.0

    def tag(self) -> str:
        head = "ORACLE labels " if self.supervision == "oracle" else ""
        learner = (f"pu C={self.pu_c:g} u={self.unlabelled_weight:g}" if self.learner == "pu"
                   else f"knn k={self.k} {self.representation}/{self.weights} a={self.prior_weight:g} "
                        f"nc={self.n_components or 'raw'}")
        if self.learner == "density":
            learner = f"density ratio nc={self.n_components or 'raw'}"
        elif self.learner == "knn_pu":
            share = f"adaptive x{self.knn_weight_gain:g}" if self.knn_weight_gain > 0 else f"x{self.knn_weight:g}"
            learner = f"knn {share} + pu C={self.pu_c:g} u={self.unlabelled_weight:g}"
        elif self.learner not in ("pu", "knn"):  # bench.ycor_cluster_pu: INBC on labelled and unlabelled
            learner = f"{self.learner} nc={self.n_components or 'raw'} C={self.pu_c:g} u={self.unlabelled_weight:g}"
        if self.fleet_prior_weight > 0:
            learner += f" fleet={self.fleet_prior_weight:g}"
        if self.driven:
            learner += " +driven"
        if self.spreading > 0:
            learner += f" +spread a={self.spreading:g} k={self.spreading_k} w={self.spreading_weight:g}"
        return (f"{head}{learner} W={self.window} events={self.events}:{self.event_rate} "
                f"horizon={self.horizon:g}x{self.horizon_samples} prior={self.horizon_prior:g} "
                f"pos={self.position_bins} smooth={self.smoothing:g}"
                + ("" if self.hood == "geometric" else f" hood={self.hood}"))


def learner_features(fs: FrameSet, st: Settings) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """``(N, D')`` histograms the learner sees and their blocks: the cached colour and texture
    blocks, then (``position_bins > 0``) the image-row block of :mod:`perception.position` (the
    row, not the ground distance the onboard pipeline bins: YCOR has no camera model, and its
    footprint and horizon line are image fractions too)."""
    if st.position_bins <= 0:
        return fs.hist, list(fs.block_slices)
    from perception.position import position_histograms

    pos = position_histograms(fs.centroid[:, 1], fs.resolution[1], st.position_bins)
    start = fs.hist.shape[1]
    return (np.ascontiguousarray(np.concatenate([fs.hist, pos], 1), dtype=np.float32),
            list(fs.block_slices) + [(start, start + st.position_bins)])


def labelled_samples(fs: FrameSet, rows: np.ndarray, rng: np.random.Generator,
                     st: Settings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One frame's training samples: ``(rows of fs, labels 1/0, source index into SOURCES)``.

    Footprint (1): superpixels at least ``min_cover`` inside the footprint trapezoid and not in the
    hood. Events (0, :func:`bench.ycor_labels.event_samples`): the zone of the path, when the path
    is blocked or a spurious event fires. Driven through (1, ``st.driven``): in a frame with no
    event, the corridor ahead (:func:`bench.ycor_labels.driven_through`). Horizon (0):
    ``horizon_samples`` drawn among the
    superpixels centred above ``horizon`` H. With ``st.supervision == "oracle"`` (a reference, not
    a robot): every superpixel of the frame with its ground truth (ignored classes left out)."""
    gt = fs.gt[rows]
    if st.supervision == "oracle":
        from datasets.ycor import traversability_table

        y = traversability_table().astype(np.int64)[gt]
        return rows[y >= 0], y[y >= 0], np.zeros(int((y >= 0).sum()), np.int64)
    x_frac = fs.centroid[rows, 0] / fs.resolution[0]
    y_frac = fs.centroid[rows, 1] / fs.resolution[1]
    masked = (gt == VOID) if st.hood == "gt" else in_hood(x_frac, y_frac)
    foot = rows[(fs.footprint[rows] >= st.min_cover) & ~masked]
    idx, cause = event_samples(x_frac, y_frac, fs.class_counts[rows], gt, fs.band[rows], rng, st.event_rate,
                               st.events, st.min_cover)
    events = rows[idx]
    events = events[~np.isin(events, foot) & ~masked[idx]]
    driven = np.zeros(0, np.int64)
    if st.driven and cause is None:  # no bump or slip: in hindsight, the corridor ahead was driven over
        stretch = driven_through(x_frac, y_frac, fs.class_counts[rows])
        driven = rows[stretch[~masked[stretch]]]
        driven = driven[~np.isin(driven, foot)]
    above = np.zeros(0, np.int64)
    if st.horizon > 0 and st.horizon_samples > 0:
        up = rows[(y_frac < st.horizon) & ~masked]
        up = up[~np.isin(up, foot) & ~np.isin(up, events)]
        above = np.sort(rng.choice(up, min(st.horizon_samples, up.size), replace=False)) if up.size else above
    source = SOURCES.index("event (spurious)" if cause == "spurious" else "event (blocked)")
    return (np.r_[foot, driven, events, above],
            np.r_[np.ones(foot.size + driven.size, np.int64), np.zeros(events.size + above.size, np.int64)],
            np.r_[np.zeros(foot.size, np.int64), np.full(driven.size, SOURCES.index("driven through")),
                  np.full(events.size, source), np.full(above.size, SOURCES.index("horizon"))])


def training_samples(
    fs: FrameSet, rows: np.ndarray, rng: np.random.Generator, st: Settings
) -> tuple[np.ndarray, np.ndarray]:
    """Rows and labels of :func:`labelled_samples` (footprint 1, events and horizon 0)."""
    got, labels, _ = labelled_samples(fs, rows, rng, st)
    return got, labels


def knn_scores(st: Settings, model, hist: np.ndarray, blocks, held: dict, rows: np.ndarray, fs: FrameSet,
               prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]`` by ``inbc.BhattacharyyaKNN`` on the held samples
    (``held``: ``rows``, ``labels``, ``ids`` of the samples in the memory window)."""
    from inbc import BhattacharyyaKNN, p_traversable

    params = dict(k=st.k, weights=st.weights, prior_weight=st.prior_weight, blocks=blocks)
    if st.representation == "samples":  # ablation: no clusters, each sample votes its own label
        clf = BhattacharyyaKNN(**params).fit(hist[held["rows"]], held["labels"])
    else:
        clf = BhattacharyyaKNN.from_inbc(model, hist[held["rows"]], held["labels"], ids=held["ids"],
                                         representation=st.representation, **params)
    return p_traversable(clf, hist[rows])


def unlabelled_near_field(fs: FrameSet, seen: np.ndarray, labelled: np.ndarray) -> np.ndarray:
    """Rows of ``seen`` not in ``labelled`` whose centroid lies in the near field: what the PU
    learner takes as unlabelled."""
    rows = np.setdiff1d(seen, labelled)
    return rows[fs.centroid[rows, 1] >= NEAR_FIELD_ROW * fs.resolution[1]]


def pu_scores(st: Settings, model, hist: np.ndarray, blocks, held: dict, rows: np.ndarray, fs: FrameSet,
              prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]`` by ``inbc.PULogistic`` fitted on the held samples and, as
    unlabelled, the near-field superpixels of the held frames that carry no label. With ``prior``
    (a fitted ``PULogistic``, :func:`bench.ycor_fleet.fleet_prior`) and ``st.fleet_prior_weight``
    ``a``: the log-odds are ``(1 - a)`` this environment's plus ``a`` the prior's."""
    from scipy.special import expit

    from inbc import PULogistic, p_traversable

    unlabelled = unlabelled_near_field(fs, held["frame_rows"], held["rows"])
    clf = PULogistic(st.unlabelled_weight, st.pu_c, blocks=blocks)
    clf.fit(np.r_[hist[held["rows"]], hist[unlabelled]], np.r_[held["labels"], np.full(unlabelled.size, -1)])
    a = st.fleet_prior_weight
    if prior is None or a <= 0:
        return p_traversable(clf, hist[rows])
    return expit((1 - a) * clf.decision_function(hist[rows]) + a * prior.decision_function(hist[rows]))


def class_density_log_ratio(log_pred: np.ndarray, n_pos: np.ndarray, n_neg: np.ndarray) -> np.ndarray:
    """``(n,)`` log of the traversable over the non-traversable class density of ``n`` queries.

    Each class density is the mixture of the clusters' predictives weighted by the share of that
    class's labelled samples the cluster holds, ``sum_k (n_pos_k / N_pos) p(x | X_k)``, so the
    ratio does not lean on the rarer class being rare. ``log_pred``: ``(n, K)`` ``log p(x | X_k)``
    (``-inf`` allowed); ``n_pos``, ``n_neg``: ``(K,)`` labelled samples of each class per cluster.
    With no sample of one class the ratio is 0 (p = 0.5) everywhere."""
    from scipy.special import logsumexp

    n_pos, n_neg = np.asarray(n_pos, np.float64), np.asarray(n_neg, np.float64)
    if n_pos.sum() <= 0 or n_neg.sum() <= 0:
        return np.zeros(log_pred.shape[0])
    with np.errstate(divide="ignore"):
        lp = logsumexp(log_pred + np.log(n_pos / n_pos.sum()), axis=1)
        ln = logsumexp(log_pred + np.log(n_neg / n_neg.sum()), axis=1)
    return np.nan_to_num(lp - ln, nan=0.0, posinf=50.0, neginf=-50.0)


def density_scores(st: Settings, model, hist: np.ndarray, blocks, held: dict, rows: np.ndarray, fs: FrameSet,
                   prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]`` from INBC's own posterior predictives: the class density
    ratio of :func:`class_density_log_ratio` under the clusters of the held samples, in the
    projection INBC clusters (``projector``; None: the raw histograms)."""
    from scipy.special import expit

    ids, cluster_of_held = np.asarray(model.point_ids_), np.asarray(model.labels_)
    order = np.argsort(ids, kind="stable")
    cluster = cluster_of_held[order][np.searchsorted(ids[order], held["ids"])]
    K = model.n_clusters_
    n_pos = np.bincount(cluster, weights=(held["labels"] == 1).astype(np.float64), minlength=K)
    n_neg = np.bincount(cluster, weights=(held["labels"] == 0).astype(np.float64), minlength=K)
    Z = np.asarray(hist[rows] if projector is None else projector.transform(hist[rows]), dtype=np.float64)
    # log p(x | X_k) from the public queries: log p(k | x) + log p(x) + log N - log N_k
    sizes = np.asarray(model.cluster_sizes_, np.float64)
    with np.errstate(divide="ignore"):
        log_pred = (np.log(model.predict_proba(Z)) + model.score_samples(Z)[:, None]
                    + np.log(sizes.sum()) - np.log(sizes)[None, :])
    return expit(class_density_log_ratio(log_pred, n_pos, n_neg))


def knn_pu_scores(st: Settings, model, hist: np.ndarray, blocks, held: dict, rows: np.ndarray, fs: FrameSet,
                  prior=None, projector=None) -> np.ndarray:
    """p(traversable) of ``hist[rows]``: the log-odds of the kNN on INBC's clusters
    (:func:`knn_scores`) and of the PU learner (:func:`pu_scores`), weighted ``w = st.knn_weight``
    and ``1 - w``; with ``st.knn_weight_gain`` > 0, ``w`` follows the share of the memory's
    unlabelled near field that looks like its footprint samples (:func:`inbc.blend.adaptive_knn_weight`)."""
    from scipy.special import expit

    from inbc.blend import adaptive_knn_weight, blend_log_odds, footprint_look_alike_share

    knn = knn_scores(st, model, hist, blocks, held, rows, fs, projector=projector)
    pu = pu_scores(st, model, hist, blocks, held, rows, fs, prior=prior, projector=projector)
    w = st.knn_weight
    if st.knn_weight_gain > 0:
        unlabelled = unlabelled_near_field(fs, held["frame_rows"], held["rows"])
        share = footprint_look_alike_share(hist[held["rows"][held["labels"] == 1]], hist[unlabelled], blocks)
        w = adaptive_knn_weight(share, st.knn_weight_gain, st.knn_weight)
    return expit(blend_log_odds([knn, pu], [w, 1.0 - w]))


LEARNERS = {"knn": knn_scores, "pu": pu_scores, "density": density_scores, "knn_pu": knn_pu_scores}
# after LEARNERS: bench.ycor_cluster_pu builds on what is above
from bench.ycor_cluster_pu import CLUSTERS_UNLABELLED  # noqa: E402 - see above
from bench.ycor_cluster_pu import LEARNERS as _CLUSTER_LEARNERS  # noqa: E402 - see above

LEARNERS.update(_CLUSTER_LEARNERS)


class _Memory:
    """Per frame of the last ``window``: its samples' rows of fs, labels and INBC ids, and the rows
    of all its superpixels (``frame_rows``: what the robot saw, labelled or not)."""

    def __init__(self):
        self.frames: dict[int, dict[str, np.ndarray]] = {}

    def add(self, frame: int, **arrays: np.ndarray) -> None:
        self.frames[frame] = arrays

    def drop_except(self, recent: set[int]) -> list[dict[str, np.ndarray]]:
        old = [g for g in self.frames if g not in recent]
        return [self.frames.pop(g) for g in old]

    def joined(self) -> dict[str, np.ndarray]:
        keys = next(iter(self.frames.values())).keys()
        return {k: np.concatenate([f[k] for f in self.frames.values()]) for k in keys}


def _label_tally(
    fs: FrameSet, trav: np.ndarray, rows: np.ndarray, labels: np.ndarray, sources: np.ndarray
) -> np.ndarray:
    """``(len(SOURCES), 2)``: per label source, samples whose ground truth is known, and of them right."""
    y = trav[fs.gt[rows]]
    known = y >= 0
    out = np.zeros((len(SOURCES), 2), np.int64)
    np.add.at(out[:, 0], sources[known], 1)
    np.add.at(out[:, 1], sources[known], (y[known] == labels[known]).astype(np.int64))
    return out


def _record(scored: dict[str, list], fs: FrameSet, trav: np.ndarray, rows: np.ndarray, p: np.ndarray) -> None:
    """Append a frame's scored superpixels (ignored classes left out) to ``scored``."""
    y = trav[fs.gt[rows]]
    keep = y >= 0
    for k, v in (("p", p[keep]), ("y", y[keep]), ("cls", fs.gt[rows][keep]), ("idx", rows[keep]),
                 ("row", fs.centroid[rows[keep], 1] / fs.resolution[1])):
        scored[k].append(v)


def run_environment(fs: FrameSet, frames: list[int], trav: np.ndarray, st: Settings, seed: int,
                    adjacency=None, prior=None) -> dict:
    """Emulate one environment; returns the scored (p, y, class, row) of frames 1.., label tallies
    and timings. ``adjacency``: the ``(N, N)`` superpixel boundary lengths of ``fs`` (needed when
    ``st.smoothing > 0``; ``bench.ycor_clustering.frame_adjacency``)."""
    from inbc import INBC
    from inbc.pu_classifier import hellinger_embedding
    from perception.feature_spreading import look_alike_graph, spread_scores, spreading_solver
    from perception.projection import FeatureProjector
    from perception.smoothing import smooth_probabilities

    if st.smoothing > 0 and adjacency is None:
        raise ValueError("Settings.smoothing > 0 needs the superpixel adjacency")
    if st.learner not in LEARNERS:
        raise ValueError(f"Settings.learner must be one of {sorted(LEARNERS)}, got {st.learner!r}")
    rng = np.random.default_rng(seed)
    model = INBC(alpha=st.alpha, random_state=seed)
    projector = None
    memory = _Memory()
    scored: dict[str, list] = {"p": [], "y": [], "cls": [], "row": [], "idx": []}
    last: tuple[int, np.ndarray] | None = None  # (frame, p of all its superpixels), for an overlay
    tally = np.zeros((len(SOURCES), 2), np.int64)
    n_samples, n_events, n_clusters, t_update, t_classify = [], [], [], [], []
    hist, blocks = learner_features(fs, st)
    for t, f in enumerate(frames):
        rows = np.flatnonzero(fs.frame == f)
        if memory.frames:
            t0 = time.perf_counter()
            p = LEARNERS[st.learner](st, model, hist, blocks, memory.joined(), rows, fs, prior=prior,
                                     projector=projector)
            if st.spreading > 0:  # over the frame's look-alike superpixels (colour and texture, no row block)
                graph = look_alike_graph(hellinger_embedding(fs.hist[rows], fs.block_slices), st.spreading_k)
                p = spread_scores(p, spreading_solver(graph, st.spreading), st.spreading_weight)
            if st.horizon > 0 and st.horizon_prior != 1.0:  # geometry: above the horizon line is not ground
                p = np.where(fs.centroid[rows, 1] < st.horizon * fs.resolution[1], st.horizon_prior * p, p)
            if st.smoothing > 0:
                p = smooth_probabilities(p, adjacency[rows][:, rows], st.smoothing)
            t_classify.append(time.perf_counter() - t0)
            last = (f, p)
            _record(scored, fs, trav, rows, p)
        sample_rows, sample_labels, sources = labelled_samples(fs, rows, rng, st)
        tally += _label_tally(fs, trav, sample_rows, sample_labels, sources)
        if projector is None and st.n_components > 0:
            projector = FeatureProjector(st.n_components).partial_fit(hist[rows])  # warm-up, then frozen
        t0 = time.perf_counter()
        if sample_rows.size:
            if st.learner in CLUSTERS_UNLABELLED:  # INBC clusters the unlabelled near field too (label -1)
                extra = unlabelled_near_field(fs, rows, sample_rows)
                sample_rows, sample_labels = np.r_[sample_rows, extra], np.r_[sample_labels, np.full(extra.size, -1)]
            Z = hist[sample_rows] if projector is None else projector.transform(hist[sample_rows])
            model.partial_fit(np.asarray(Z, dtype=np.float64))
            memory.add(f, rows=sample_rows, labels=sample_labels, ids=np.asarray(model.last_ids_, dtype=np.int64),
                       frame_rows=rows)  # every superpixel of the frame, labelled or not
        old = memory.drop_except(set(frames[max(0, t + 1 - st.window) : t + 1]))  # the last W frames
        if old:
            model.remove(np.concatenate([g["ids"] for g in old]))
        t_update.append(time.perf_counter() - t0)
        n_samples.append(int((sample_labels >= 0).sum()))
        n_events.append(int((sample_labels == 0).sum()))
        n_clusters.append(int(model.n_clusters_) if memory.frames else 0)
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in scored.items()}
    return {
        "last": last,
        **cat,
        "y": cat["y"].astype(np.int64),
        "cls": cat["cls"].astype(np.int64),
        "idx": cat["idx"].astype(np.int64),
        "tally": tally,
        "samples_per_frame": float(np.mean(n_samples)),
        "negatives_per_frame": float(np.mean(n_events)),
        "clusters_mean": float(np.mean(n_clusters)),
        "update_ms": float(np.median(t_update) * 1e3) if t_update else None,
        "classify_ms": float(np.median(t_classify) * 1e3) if t_classify else None,
    }


def save_overlay(frame: int, p: np.ndarray, fs: FrameSet, path) -> bool:
    """Green/red overlay (``perception.overlay``) of a frame's scores; False if the re-segmentation
    does not reproduce the cached superpixels (then nothing is written)."""
    from bench.ycor_clustering import ITERATIONS, RULER
    from datasets import ycor
    from perception import overlay, superpixels

    rgb, _ = ycor.load_frame(fs.root, frame)
    sp = superpixels.segment(rgb, size=fs.size, ruler=RULER, iterations=ITERATIONS)
    if int(sp.max()) + 1 != p.size:
        return False
    overlay.save_png(path, overlay.overlay(rgb, overlay.probability_map(sp, p)))
    return True


def label_precision(tally: np.ndarray) -> dict[str, dict]:
    """Per label source: samples with a known ground truth, and the share whose label is right."""
    return {name: {"n": int(n), "right": (float(r / n) if n else None)} for name, (n, r) in zip(SOURCES, tally)}


def evaluate(fs: FrameSet, st: Settings, overlay_dir=None, prior=None, adjacency=None) -> dict:
    """Run every block of ``fs``; per block and pooled scores in every scope, label precision.
    ``prior``: the fleet prior of ``st.fleet_prior_weight`` (:func:`bench.ycor_fleet.fleet_prior`);
    ``adjacency``: the superpixel graph of ``fs`` when the caller has it (default: the cached one)."""
    if st.fleet_prior_weight > 0 and prior is None:
        raise ValueError("Settings.fleet_prior_weight > 0 needs evaluate(prior=bench.ycor_fleet.fleet_prior(...))")
    from datasets.ycor import traversability_table

    trav = traversability_table().astype(np.int64)
    out: dict = {"settings": asdict(st), "size": fs.size, "split": fs.split, "blocks": {}}
    pooled: dict[str, list] = {"p": [], "y": [], "cls": [], "row": [], "idx": [], "block": []}
    tally = np.zeros((len(SOURCES), 2), np.int64)
    if adjacency is None and st.smoothing > 0:
        adjacency = frame_adjacency(fs)
    for b, (name, frames) in enumerate(block_frames(fs.split).items()):
        r = run_environment(fs, frames, trav, st, seed=b, adjacency=adjacency, prior=prior)
        out["blocks"][name] = {
            **scoped_metrics(r["p"], r["y"], r["cls"], r["row"]),
            **{
                k: r[k]
                for k in ("samples_per_frame", "negatives_per_frame", "clusters_mean", "update_ms", "classify_ms")
            },
        }
        for k in ("p", "y", "cls", "row", "idx"):
            pooled[k].append(r[k])
        pooled["block"].append(np.full(len(r["p"]), b, np.int64))
        tally += r["tally"]
        if overlay_dir is not None and r["last"] is not None:
            overlay_dir.mkdir(parents=True, exist_ok=True)
            f, p_last = r["last"]
            save_overlay(f, p_last, fs, overlay_dir / f"ycor_s{fs.size}_iid{f:06d}.png")
    p, y, c, row, idx, block = (np.concatenate(pooled[k]) for k in ("p", "y", "cls", "row", "idx", "block"))
    out["all"] = scoped_metrics(p, y, c, row)
    out["all"]["mean_p_per_class"] = {int(k): float(p[c == k].mean()) for k in np.unique(c)}
    for scope, summary in block_summary(out["blocks"]).items():
        out["all"][scope].update(summary)
    out["labels"] = label_precision(tally)
    out["scored"] = {
        "p": p,
        "y": y,
        "cls": c,
        "row": row,
        "idx": idx,
        "block": block,
    }  # for the references on the same superpixels (not in the JSON)
    return out


def reference_row_baseline(res: dict) -> dict:
    """The image-row baseline scored on the superpixels ``res`` scored, pooled and per block."""
    s = res["scored"]
    return per_block_metrics(image_row_baseline(s["row"]), s["y"], s["cls"], s["row"], s["block"], list(res["blocks"]))


DEFAULT_NAME = "kNN on INBC's clusters + PU learner, the kNN's weight from the ground (defaults)"
KNN_NAME = "kNN on INBC's clusters (the default's kNN alone)"
PU_NAME = "PU learner (the default's PU learner alone)"
FLEET_NAME = "PU learner + fleet prior (PU on the other split's robot labels, a = 0.5)"
FLEET = Settings(learner="pu", fleet_prior_weight=0.5)  # a = 0.5: the two log-odds weigh the same (not tuned)

# The PU learner alone: the default's other half, and the learner of the studies built on it (descriptors,
# cameras, the supervised bounds' robot row, the settings sweep)
PU_LEARNER = Settings(learner="pu")
# The learners measured side by side (the first is the default), and the references.
EARLIER_KNN = Settings(learner="knn", horizon_prior=1.0, window=5, spreading=0.0)
COMPARED = {
    DEFAULT_NAME: Settings(),
    "kNN + PU learner, fixed kNN weight 0.5": Settings(knn_weight_gain=0.0),
    KNN_NAME: Settings(learner="knn"),
    PU_NAME: PU_LEARNER,
    FLEET_NAME: FLEET,  # only with comparison(fleet_fs=...)
    "PU learner, no spreading over look-alikes": replace(PU_LEARNER, spreading=0.0),
    "PU learner, no horizon rule": replace(PU_LEARNER, horizon=0.0),
    "PU learner, no row block": replace(PU_LEARNER, position_bins=0),
    "INBC density ratio (its clusters' predictives, traversable against non-traversable)": Settings(learner="density"),
    "kNN, the earlier defaults, with spreading over look-alikes": replace(EARLIER_KNN, spreading=Settings.spreading),
    "kNN, the earlier defaults": EARLIER_KNN,
    "kNN, the earlier defaults, no horizon rule": replace(EARLIER_KNN, horizon=0.0),
    "kNN, the earlier defaults and event emulation (ground-truth classes, hood by ground truth)":
        replace(EARLIER_KNN, events="classes", hood="gt"),
    "the paper's method (eq. 22 labels, cluster means, k = 3, plain vote; no horizon, row block, smoothing)":
        Settings(learner="knn", representation="mean", k=3, prior_weight=0.0, horizon=0.0, horizon_prior=1.0,
                 position_bins=0, smoothing=0.0, window=5, spreading=0.0),
}
ORACLE = Settings(learner="knn", horizon_prior=1.0, supervision="oracle", representation="samples", window=1,
                  spreading=0.0)
