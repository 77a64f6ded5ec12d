"""The run's figures (matplotlib, Agg): Figs. 7/8 (per-frame AUC over time, one memory each) and the
pooled ROC curves, drawn so that a person reads them at a glance.

- Figs. 7/8: environment changes as dashed lines; bumper and slip events as markers on the time
  axis; spans where labelling was paused shaded, each with the reason (the devices that were
  stale or disconnected then; pauses too close to be told apart share one label); the legend
  outside the axes, so it covers no data and no label.
- ROC: one curve per environment and one for the whole drive, each pooling every scored
  superpixel of its frames (near field, sky ignored) into one ROC; the legend gives each curve's
  AUC and number of superpixels, and a note under the axes says what "pooled" means.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PausedSpan", "auc_figure", "draw_auc_figure", "pause_labels", "paused_spans", "roc_figure"]

_EVENT_STYLE = {"bumper": ("v", "tab:red", "bumper event"), "slip": ("D", "tab:orange", "slip event")}


@dataclass(frozen=True)
class PausedSpan:
    t0: float
    t1: float
    reason: str


def paused_spans(paused: list[tuple[float, str]], gap_s: float) -> list[PausedSpan]:
    """Consecutive paused frames ``(t, reason)`` (within ``gap_s`` of each other, same reason) as spans."""
    spans: list[PausedSpan] = []
    for t, reason in paused:
        if spans and spans[-1].reason == reason and t - spans[-1].t1 <= gap_s:
            spans[-1] = PausedSpan(spans[-1].t0, t, reason)
        else:
            spans.append(PausedSpan(t, t, reason))
    return spans


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pause_labels(spans: list[PausedSpan], min_gap_s: float) -> list[tuple[float, str]]:
    """One label ``(t, text)`` per group of spans whose centres lie within ``min_gap_s`` of the
    group's first (labels closer than that would print over each other), each reason once."""
    groups: list[list[PausedSpan]] = []
    for s in spans:
        if groups and (s.t0 + s.t1) / 2 - (groups[-1][0].t0 + groups[-1][0].t1) / 2 < min_gap_s:
            groups[-1].append(s)
        else:
            groups.append([s])
    labels = []
    for g in groups:
        reasons = "; ".join(dict.fromkeys(s.reason for s in g))
        head = "paused" if len(g) == 1 else f"paused x{len(g)}"
        labels.append(((g[0].t0 + g[-1].t1) / 2, f"{head}: {reasons}"))
    return labels


def draw_auc_figure(title: str, t: list[float], auc: list[float], changes: list[tuple[float, str]],
                    spans: list[PausedSpan], events: list[tuple[float, str]], half_frame_s: float = 0.25):
    """The figure of :func:`auc_figure`, not saved: the legend outside the axes, on the right, so
    it hides nothing; pauses closer than 2 % of the time axis share one label."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10.5, 3.8), layout="constrained")
    ax.plot(t, auc, ".", ms=3, alpha=0.5, label="per frame")
    if len(auc) >= 5:
        k = min(9, len(auc))
        smooth = np.convolve(auc, np.ones(k) / k, mode="valid")
        ax.plot(t[k // 2: k // 2 + len(smooth)], smooth, "-", lw=2, label=f"running mean ({k} frames)")
    for i, s in enumerate(spans):
        ax.axvspan(s.t0 - half_frame_s, s.t1 + half_frame_s, color="0.85", lw=0,
                   label="labelling paused" if i == 0 else None)
    extent = max([*t, *(s.t1 for s in spans), 1.0]) - min([*t, *(s.t0 for s in spans), 0.0])
    for tl, text in pause_labels(spans, min_gap_s=0.02 * extent):
        ax.text(tl, 0.03, text, ha="center", va="bottom", fontsize=7, rotation=90, color="0.3")
    for kind, (marker, colour, label) in _EVENT_STYLE.items():
        ts = [te for te, k in events if k == kind]
        if ts:
            ax.plot(ts, [0.0] * len(ts), marker, color=colour, ms=8, clip_on=False, ls="none",
                    label=f"{label} ({len(ts)})")
    for tc, env in changes:
        ax.axvline(tc, color="k", ls="--", lw=0.8)
        ax.text(tc, 1.01, f" {env}", va="bottom", fontsize=9)
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel("drive time (s)")
    ax.set_ylabel("ROC AUC (near field)")
    ax.set_title(title, pad=16)
    fig.legend(loc="outside right upper", fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def auc_figure(path: Path, title: str, t: list[float], auc: list[float], changes: list[tuple[float, str]],
               spans: list[PausedSpan], events: list[tuple[float, str]], half_frame_s: float = 0.25) -> Path:
    """One memory's per-frame AUC over drive time (s), with what explains its dips, saved to ``path``."""
    fig = draw_auc_figure(title, t, auc, changes, spans, events, half_frame_s)
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def roc_figure(path: Path, curves: dict[str, list[tuple[str, np.ndarray, np.ndarray, float, int]]]) -> Path:
    """``curves``: learner -> ``[(label, fpr, tpr, auc, n), ...]``; the ``all`` curve drawn bold."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 5.0), squeeze=False)
    for ax, (name, rows) in zip(axes[0], curves.items()):
        for label, fpr, tpr, auc, n in rows:
            ax.plot(fpr, tpr, lw=2.5 if label == "all" else 1.2,
                    label=f"{'whole drive' if label == 'all' else label}: AUC {auc:.3f}, {n} superpixels")
        ax.plot([0, 1], [0, 1], "k:", lw=0.8, label="chance")
        ax.set_title(f"ROC, memory {name}")
        ax.set_xlabel("false positive rate")
        ax.set_ylabel("true positive rate")
        ax.legend(loc="lower right", fontsize=8)
        ax.grid(alpha=0.3)
    fig.text(0.5, 0.01, "pooled: every scored superpixel (near field, sky ignored) of the frames of an environment, "
             "or of the whole drive, ranked together in one ROC", ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
