"""What a run leaves behind: the overlay video, the paper's Figs. 7 and 8, ROC curves, a summary.

:class:`RunOutputs` takes the pipeline's outputs as they come (``add``) and writes, at
``finish``: ``fig7_auc_memory_<m0>.png`` and ``fig8_auc_memory_<m1>.png`` (per-frame ROC AUC over
time for each learner, environment changes marked), ``roc_curves.png`` (pooled per environment,
per learner), ``summary.json`` and the table it prints. The overlay video (``overlay.mp4``, or a
PNG sequence under ``overlay/`` when no MP4 encoder is available) is written frame by frame.
"""
from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from onboard.evaluation import FrameMetrics, finite_auc
from onboard.pipeline import FrameResult
from perception.overlay import overlay

__all__ = ["RunOutputs", "compose_view", "grid_image"]


def grid_image(grid: np.ndarray, size: int = 240) -> np.ndarray:
    """``(size, size, 3)`` RGB bird's-eye view of a ``(X, Y)`` grid: forward up, left on the left."""
    g = grid[::-1, ::-1]  # rows: far x at the top; columns: +y (left) on the left
    rgb = np.full((*g.shape, 3), 40, np.uint8)
    known = np.isfinite(g)
    p = g[known][:, None]
    rgb[known] = np.clip(p * np.array([0, 220, 0]) + (1 - p) * np.array([230, 0, 0]), 0, 255).astype(np.uint8)
    return cv2.resize(rgb, (size, size), interpolation=cv2.INTER_NEAREST)


def compose_view(result: FrameResult, learner: str | None = None, text: str = "") -> np.ndarray:
    """The camera frame with its traversability overlay, the bird's-eye grid beside it."""
    view = overlay(result.image, result.prob_map(learner))
    h = view.shape[0]
    side = np.zeros((h, h // 2, 3), np.uint8)
    g = grid_image(result.grid, h // 2)
    side[: g.shape[0]] = g
    out = np.ascontiguousarray(np.concatenate([view, side], axis=1))
    if text:
        cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return out


@dataclass
class _Curve:
    t: list[float] = field(default_factory=list)
    auc: list[float] = field(default_factory=list)


class RunOutputs:
    """Collects a run's outputs and writes the files into ``directory``."""

    def __init__(self, directory: str | Path, learners: list[str], *, video: bool = True, video_every: int = 1,
                 fps: float = 5.0) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.learners = learners
        self.video_every = video_every
        self.fps = fps
        self.metrics: list[FrameMetrics] = []
        self.frames = 0
        self.process_s: list[float] = []
        self.paused_frames = 0
        self._video: cv2.VideoWriter | None = None
        self._video_on = video
        self._png_dir: Path | None = None
        self.video_path: Path | None = None
        self._last_auc: dict[str, float | None] = {}
        self._env = ""
        self.t0: float | None = None  # time of the first frame: figures count drive time from it
        self.paused_t: list[float] = []

    # -- streaming --------------------------------------------------------------------------------

    def add(self, out: Any) -> np.ndarray | None:
        """Take one pipeline output; returns the composed overlay view for a frame (else None)."""
        if isinstance(out, FrameMetrics):
            self.metrics.append(out)
            self._last_auc, self._env = out.auc, out.environment
            return None
        if not isinstance(out, FrameResult):
            return None
        self.frames += 1
        if self.t0 is None:
            self.t0 = out.t
        self.process_s.append(out.process_s)
        self.paused_frames += int(out.labelling_paused)
        if out.labelling_paused:
            self.paused_t.append(out.t - self.t0)
        aucs = " ".join(f"{k}:{'-' if v is None else f'{v:.2f}'}" for k, v in self._last_auc.items())
        text = f"t={out.t - self.t0:6.1f}s {self._env} AUC {aucs}" + (" LABELLING PAUSED" if out.labelling_paused else "")
        view = compose_view(out, text=text)
        if self._video_on and (self.frames - 1) % self.video_every == 0:
            self._write_video(view)
        return view

    def _write_video(self, view: np.ndarray) -> None:
        bgr = cv2.cvtColor(view, cv2.COLOR_RGB2BGR)
        if self._video is None and self._png_dir is None:
            path = self.dir / "overlay.mp4"
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps / self.video_every,
                                     (view.shape[1], view.shape[0]))
            if writer.isOpened():
                self._video, self.video_path = writer, path
            else:  # no MP4 encoder in this OpenCV build: a PNG sequence instead
                self._png_dir = self.dir / "overlay"
                self._png_dir.mkdir(exist_ok=True)
                self.video_path = self._png_dir
        if self._video is not None:
            self._video.write(bgr)
        else:
            assert self._png_dir is not None
            cv2.imwrite(str(self._png_dir / f"{self.frames:06d}.png"), bgr)

    # -- the end ----------------------------------------------------------------------------------

    def curves(self) -> dict[str, _Curve]:
        out = {name: _Curve() for name in self.learners}
        for m in self.metrics:
            for name in self.learners:
                a = m.auc.get(name)
                if a is not None:
                    out[name].t.append(m.t - (self.t0 or 0.0))
                    out[name].auc.append(a)
        return out

    def environment_changes(self) -> list[tuple[float, str]]:
        changes, last = [], None
        for m in self.metrics:
            if m.environment != last:
                changes.append((m.t - (self.t0 or 0.0), m.environment))
                last = m.environment
        return changes

    def segments(self) -> list[tuple[str, list[FrameMetrics]]]:
        """The drive cut where the environment changes: ``("T2 back", metrics)``; a second visit
        of an environment is ``back``, the first ``out`` (the turn-around environment has one)."""
        out: list[tuple[str, list[FrameMetrics]]] = []
        seen: dict[str, int] = defaultdict(int)
        for m in self.metrics:
            if not out or out[-1][1][-1].environment != m.environment:
                seen[m.environment] += 1
                out.append((f"{m.environment} {'out' if seen[m.environment] == 1 else 'back'}", []))
            out[-1][1].append(m)
        return out

    def summary(self, adapt_auc: float = 0.8) -> dict[str, Any]:
        """Per drive segment and learner: frames, mean/median per-frame AUC, pooled AUC, full-frame
        AUC, and ``adapt_s``: seconds from entering the segment until a 3-frame running mean of the
        AUC first reaches ``adapt_auc``."""
        rows = []
        for label, ms in [*self.segments(), ("all", self.metrics)]:
            for name in self.learners:
                scored = [m for m in ms if m.auc.get(name) is not None]
                aucs = [m.auc[name] for m in scored]
                fulls = [m.auc_full[name] for m in ms if m.auc_full.get(name) is not None]
                y = np.concatenate([m.y for m in ms]) if ms else np.zeros(0)
                p = np.concatenate([m.p[name] for m in ms]) if ms else np.zeros(0)
                pooled = finite_auc(y, p)
                adapt = None
                if label != "all" and len(aucs) >= 3:
                    run = np.convolve(aucs, np.ones(3) / 3, mode="valid")
                    hit = np.flatnonzero(run >= adapt_auc)
                    adapt = float(scored[hit[0] + 2].t - ms[0].t) if hit.size else None
                rows.append({"segment": label, "memory": name, "frames": len(aucs),
                             "mean_auc": float(np.mean(aucs)) if aucs else None,
                             "median_auc": float(np.median(aucs)) if aucs else None,
                             "pooled_auc": pooled,
                             "mean_auc_full_frame": float(np.mean(fulls)) if fulls else None,
                             "adapt_s": adapt})
        ms = np.asarray(self.process_s) * 1e3
        return {"rows": rows, "frames": self.frames, "paused_frames": self.paused_frames,
                "frame_ms_median": float(np.median(ms)) if ms.size else None,
                "frame_ms_p95": float(np.percentile(ms, 95)) if ms.size else None,
                "environment_changes": self.environment_changes()}

    def table(self, summary: dict[str, Any]) -> str:
        from onboard.tables import markdown_table

        def f(v):
            return "-" if v is None else v

        return markdown_table(["segment", "memory", "frames", "mean AUC", "median AUC", "pooled AUC",
                               "mean AUC (full frame)", "s to AUC 0.8"],
                              [[r["segment"], r["memory"], r["frames"], f(r["mean_auc"]), f(r["median_auc"]),
                                f(r["pooled_auc"]), f(r["mean_auc_full_frame"]), f(r["adapt_s"])]
                               for r in summary["rows"]])

    def plot(self) -> list[Path]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from sklearn.metrics import roc_curve

        paths = []
        curves = self.curves()
        changes = self.environment_changes()
        for fig_no, name in zip((7, 8), self.learners):
            c = curves[name]
            fig, ax = plt.subplots(figsize=(9, 3.6))
            ax.plot(c.t, c.auc, ".", ms=3, alpha=0.5, label="per frame")
            if len(c.auc) >= 5:
                k = min(9, len(c.auc))
                smooth = np.convolve(c.auc, np.ones(k) / k, mode="valid")
                ax.plot(c.t[k // 2: k // 2 + len(smooth)], smooth, "-", lw=2, label=f"running mean ({k} frames)")
            for i, t in enumerate(self.paused_t):
                ax.axvspan(t - 0.25, t + 0.25, color="0.85", lw=0, label="labelling paused" if i == 0 else None)
            for t, env in changes:
                ax.axvline(t, color="k", ls="--", lw=0.8)
                ax.text(t, 1.01, f" {env}", va="bottom", fontsize=9)
            ax.set_ylim(0.0, 1.05)
            ax.set_xlabel("drive time (s)")
            ax.set_ylabel("ROC AUC")
            ax.set_title(f"Fig. {fig_no}: AUC over time, memory {name}", pad=16)
            ax.legend(loc="lower right", fontsize=8)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            path = self.dir / f"fig{fig_no}_auc_memory_{name}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
        fig, axes = plt.subplots(1, len(self.learners), figsize=(5 * len(self.learners), 4.6), squeeze=False)
        envs = sorted({m.environment for m in self.metrics})
        for ax, name in zip(axes[0], self.learners):
            for env in [*envs, "all"]:
                ms = [m for m in self.metrics if env == "all" or m.environment == env]
                if not ms:
                    continue
                y = np.concatenate([m.y for m in ms])
                p = np.concatenate([m.p[name] for m in ms])
                keep = np.isfinite(p)
                if keep.sum() == 0 or len(set(y[keep])) < 2:
                    continue
                fpr, tpr, _ = roc_curve(y[keep], p[keep])
                ax.plot(fpr, tpr, lw=2.5 if env == "all" else 1.2, label=env)
            ax.plot([0, 1], [0, 1], "k:", lw=0.8)
            ax.set_title(f"ROC, memory {name}")
            ax.set_xlabel("false positive rate")
            ax.set_ylabel("true positive rate")
            ax.legend(loc="lower right")
            ax.grid(alpha=0.3)
        fig.tight_layout()
        path = self.dir / "roc_curves.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
        return paths

    def finish(self) -> dict[str, Any]:
        if self._video is not None:
            self._video.release()
            self._video = None
        summary = self.summary()
        summary["files"] = [str(p) for p in self.plot()] if self.metrics else []  # no truth, no figures
        if self.video_path is not None:
            summary["files"].append(str(self.video_path))
        (self.dir / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
        return summary
