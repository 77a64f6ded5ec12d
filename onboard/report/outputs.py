"""What a run leaves behind: the overlay video, the paper's Figs. 7 and 8, ROC curves, a summary.

:class:`RunOutputs` takes the pipeline's outputs as they come (``add``; a paused frame carries
its reason) and writes, at ``finish``: ``fig7_auc_memory_<m0>.png``
and ``fig8_auc_memory_<m1>.png`` (per-frame ROC AUC over time for each learner, environment
changes, bumper and slip events and labelling pauses with their reason marked; see
:mod:`onboard.report.figures`), ``roc_curves.png`` (pooled per environment, per learner),
``summary.json`` and the table it prints. The overlay video's frames are
:func:`onboard.report.views.compose_view` (the overlay beside the metric grid panel). The overlay video
(``overlay.mp4``, H.264 with each frame at its own time: :mod:`onboard.report.video`; a PNG sequence
under ``overlay/`` when PyAV has no libx264) is written frame by frame.
"""
from __future__ import annotations

import json
from collections import defaultdict, deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from estimation.state import TerrainEvent
from onboard.core.frames import FrameMetrics, FrameResult
from onboard.core.scoring import PooledROC
from onboard.report.figures import auc_figure, paused_spans, roc_figure
from onboard.report.video import H264Writer, h264_available
from onboard.report.views import GridExtent, compose_view, grid_image

__all__ = ["RunOutputs", "compose_view", "grid_image", "GridExtent"]


#: pipeline times per frame a run keeps: 100,000 frames are 1.9 hours at 15 frames/s, 3 MB
FRAME_TIMES_KEPT = 100_000


@dataclass
class _Curve:
    t: list[float] = field(default_factory=list)
    auc: list[float] = field(default_factory=list)


class RunOutputs:
    """Collects a run's outputs and writes the files into ``directory``.

    ``metrics`` keeps each scored frame's AUCs, not its scores: those are counted into the pooled
    ROCs (:class:`onboard.core.scoring.PooledROC`) of its drive segment, its environment and the
    whole drive, so a long run with ground truth holds a bounded amount of them.
    """

    def __init__(self, directory: str | Path, learners: list[str], *, video: bool = True, video_every: int = 1,
                 fps: float = 5.0, grid: GridExtent | None = None) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.learners = learners
        self.video_every = video_every
        self.fps = fps
        self.metrics: list[FrameMetrics] = []  # per frame: AUCs, no scores
        self._segment_roc: list[dict[str, PooledROC]] = []  # aligned with segments()
        self._env_roc: dict[str, dict[str, PooledROC]] = {}
        self._all_roc: dict[str, PooledROC] = {}
        self.frames = 0
        # the pipeline's time of the latest FRAME_TIMES_KEPT frames (the summary's median and p95 are theirs)
        self.process_s: deque[float] = deque(maxlen=FRAME_TIMES_KEPT)
        self.paused_frames = 0
        self.labelling_pauses = 0
        self._was_paused = False
        self._video: H264Writer | None = None
        self._video_on = video
        self._png_dir: Path | None = None
        self.video_path: Path | None = None
        self._last_auc: dict[str, float | None] = {}
        self._env = ""
        self.t0: float | None = None  # time of the first frame: figures count drive time from it
        self.paused_t: list[float] = []  # drive time of each paused frame
        self.paused: list[tuple[float, str]] = []  # (drive time, why) of each paused frame
        self.events: list[tuple[float, str]] = []  # (host time, "bumper" | "slip") of each terrain event
        self.grid_extent = grid or GridExtent()

    # -- streaming --------------------------------------------------------------------------------

    def add(self, out: Any) -> np.ndarray | None:
        """Take one pipeline output; returns the composed overlay view for a frame (else None)."""
        if isinstance(out, FrameMetrics):
            self._pool(out)
            self._last_auc, self._env = out.auc, out.environment
            return None
        if isinstance(out, TerrainEvent):
            self.events.append((out.t, out.kind.value))
            return None
        if not isinstance(out, FrameResult):
            return None
        self.frames += 1
        if self.t0 is None:
            self.t0 = out.t
        self.process_s.append(out.process_s)
        self.paused_frames += int(out.labelling_paused)
        # a pause begins on a paused frame after one that was not (what the live DeviceMonitor counts)
        self.labelling_pauses += out.labelling_paused and not self._was_paused
        self._was_paused = out.labelling_paused
        if out.labelling_paused:
            self.paused_t.append(out.t - self.t0)
            self.paused.append((out.t - self.t0, out.pause_reason or "a required input is silent"))
        aucs = " ".join(f"{k}:{'-' if v is None else f'{v:.2f}'}" for k, v in self._last_auc.items())
        text = f"t={out.t - self.t0:6.1f}s {self._env} AUC {aucs}" + (
            " LABELLING PAUSED" if out.labelling_paused else ""
        )
        view = compose_view(out, text=text, extent=self.grid_extent)
        if self._video_on and (self.frames - 1) % self.video_every == 0:
            self._write_video(view, out.t)
        return view

    def _pool(self, m: FrameMetrics) -> None:
        """Count a frame's scores into its pooled ROCs; keep the frame's metrics without them."""
        if not self.metrics or self.metrics[-1].environment != m.environment:
            self._segment_roc.append({})
        groups = (self._segment_roc[-1], self._env_roc.setdefault(m.environment, {}), self._all_roc)
        for name, p in m.p.items():
            frame = PooledROC()
            frame.add(m.y, p)  # binned once, counted into each group
            for group in groups:
                group.setdefault(name, PooledROC()).merge(frame)
        # fresh empty arrays: a zero-length slice would keep the frame's arrays alive
        self.metrics.append(replace(m, y=np.zeros(0, m.y.dtype), p={k: np.zeros(0, v.dtype) for k, v in m.p.items()}))

    def _write_video(self, view: np.ndarray, t: float) -> None:
        if self._video is None and self._png_dir is None:
            if h264_available():
                self._video = H264Writer(self.dir / "overlay.mp4", fps=self.fps / self.video_every)
                self.video_path = self._video.path
            else:  # no H.264 encoder: a PNG sequence instead
                self._png_dir = self.dir / "overlay"
                self._png_dir.mkdir(exist_ok=True)
                self.video_path = self._png_dir
        if self._video is not None:
            self._video.write(view, t)
        else:
            assert self._png_dir is not None
            cv2.imwrite(str(self._png_dir / f"{self.frames:06d}.png"), cv2.cvtColor(view, cv2.COLOR_RGB2BGR))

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
        pooled_rocs = [*self._segment_roc, self._all_roc]
        for (label, ms), rocs in zip([*self.segments(), ("all", self.metrics)], pooled_rocs):
            for name in self.learners:
                with_auc = [(m, auc) for m in ms if (auc := m.auc.get(name)) is not None]
                scored, aucs = [m for m, _ in with_auc], [auc for _, auc in with_auc]
                fulls = [full for m in ms if (full := m.auc_full.get(name)) is not None]
                pooled = rocs[name].auc() if name in rocs else None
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
                "labelling_pauses": self.labelling_pauses,
                "frame_ms_median": float(np.median(ms)) if ms.size else None,
                "frame_ms_p95": float(np.percentile(ms, 95)) if ms.size else None,
                "environment_changes": self.environment_changes()}

    def table(self, summary: dict[str, Any]) -> str:
        from onboard.report.tables import markdown_table

        def f(v):
            return "-" if v is None else v

        # the near field (superpixels below the row of flat ground perception.score_max_distance_m
        # ahead) is where the robot decides where to drive: it leads; the whole frame comes last
        return markdown_table(["segment", "memory", "frames", "near-field mean AUC", "near-field median AUC",
                               "near-field pooled AUC", "mean AUC (full frame)", "s to near-field AUC 0.8"],
                              [[r["segment"], r["memory"], r["frames"], f(r["mean_auc"]), f(r["median_auc"]),
                                f(r["pooled_auc"]), f(r["mean_auc_full_frame"]), f(r["adapt_s"])]
                               for r in summary["rows"]])

    def plot(self) -> list[Path]:
        """Figs. 7/8 (the first two learners) and the ROC curves; returns their paths."""
        paths = []
        curves = self.curves()
        changes = self.environment_changes()
        spans = paused_spans(self.paused, gap_s=2.5 / max(self.fps, 1e-9))
        t0 = self.t0 or 0.0
        events = [(t - t0, kind) for t, kind in self.events]
        for fig_no, name in zip((7, 8), self.learners):
            c = curves[name]
            paths.append(auc_figure(self.dir / f"fig{fig_no}_auc_memory_{name}.png",
                                    f"Fig. {fig_no}: AUC over time, memory {name}", c.t, c.auc, changes, spans,
                                    events, half_frame_s=0.5 / max(self.fps, 1e-9)))
        paths.append(roc_figure(self.dir / "roc_curves.png", self.roc_curves()))
        return paths

    def roc_curves(self) -> dict[str, list[tuple[str, np.ndarray, np.ndarray, float, int]]]:
        """learner -> ``[(environment or "all", fpr, tpr, pooled AUC, superpixels)]``."""
        out: dict[str, list] = {}
        groups = [*sorted(self._env_roc.items()), ("all", self._all_roc)]
        for name in self.learners:
            rows = out[name] = []
            for env, rocs in groups:
                roc = rocs.get(name)
                if roc is None or (auc := roc.auc()) is None:
                    continue
                fpr, tpr = roc.roc()
                rows.append((env, fpr, tpr, auc, roc.n))
        return out

    def finish(self) -> dict[str, Any]:
        if self._video is not None:
            self._video.close()
            self._video = None
        summary = self.summary()
        summary["files"] = [str(p) for p in self.plot()] if self.metrics else []  # no truth, no figures
        if self.video_path is not None:
            summary["files"].append(str(self.video_path))
        (self.dir / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
        return summary
