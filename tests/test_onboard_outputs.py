"""The overlay video's grid panel, and what Figs. 7/8 and the ROC figure are told to show."""
from __future__ import annotations

import numpy as np

from estimation.state import EventKind, TerrainEvent, VehicleState
from onboard.core.frames import FrameMetrics, FrameResult
from onboard.report.figures import PausedSpan, draw_auc_figure, pause_labels, paused_spans
from onboard.report.outputs import RunOutputs
from onboard.report.views import GridExtent, compose_view, grid_panel, panel_width


def _grid() -> np.ndarray:
    g = np.full((100, 100), np.nan, np.float32)  # (X, Y): 10 m ahead, +-5 m, 0.1 m cells
    g[50:, :] = 1.0  # far half traversable
    g[:50, :50] = 0.0  # near right quarter (y < 0: columns count from y = -5 m) not traversable
    return g


def test_grid_panel_draws_the_grid_to_scale_forward_up_with_the_colour_bar():
    extent = GridExtent(0.0, 10.0, 5.0)
    h = 480
    panel = grid_panel(_grid(), extent, h, panel_width(extent, h))
    green = (panel[..., 1] > 200) & (panel[..., 0] < 30)
    red = (panel[..., 0] > 200) & (panel[..., 1] < 30)
    rows_g, cols_g = np.nonzero(green[:, :-40])  # the grid, the colour bar left out
    rows_r, cols_r = np.nonzero(red[:, :-40])
    assert rows_g.max() < rows_r.min()  # far (traversable) above near
    assert cols_r.min() > (cols_g.min() + cols_g.max()) / 2  # y < 0 (right) on the right
    # no empty half: the grid spans most of the panel's height, square cells (10 m x 10 m)
    span_rows = max(rows_g.max(), rows_r.max()) - min(rows_g.min(), rows_r.min())
    span_cols = cols_g.max() - cols_g.min()
    assert span_rows > 0.8 * h and abs(span_rows - span_cols) <= 3
    # the colour bar: green at its top, red at its bottom, in the panel's right margin
    bar = panel[:, -40:]
    assert ((bar[..., 1] > 200) & (bar[..., 0] < 30)).any() and ((bar[..., 0] > 200) & (bar[..., 1] < 30)).any()
    # the vehicle (blue) at x = 0: the grid's near edge
    blue = np.nonzero((panel[..., 2] > 200) & (panel[..., 0] < 120))[0]
    assert blue.size and abs(np.median(blue) - rows_r.max()) < 0.05 * h


def test_compose_view_puts_the_panel_beside_the_frame_at_its_height():
    image = np.zeros((240, 320, 3), np.uint8)
    result = FrameResult(frame_id=0, t=0.0, image=image, segments=np.zeros((240, 320), np.int32),
                         p={"5s": np.array([0.5])}, grid=_grid())
    view = compose_view(result, extent=GridExtent(0.0, 10.0, 5.0))
    assert view.shape == (240, 320 + panel_width(GridExtent(0.0, 10.0, 5.0), 240), 3)


def test_paused_spans_merge_consecutive_frames_with_one_reason():
    spans = paused_spans([(1.0, "imu stale"), (1.25, "imu stale"), (1.5, "imu stale"), (9.0, "imu stale"),
                          (9.25, "bumper disconnected")], gap_s=0.6)
    assert spans == [PausedSpan(1.0, 1.5, "imu stale"), PausedSpan(9.0, 9.0, "imu stale"),
                     PausedSpan(9.25, 9.25, "bumper disconnected")]


def test_run_outputs_record_events_pause_reasons_and_pooled_curves(tmp_path):
    out = RunOutputs(tmp_path, ["5s"], video=False, fps=4.0)
    rng = np.random.default_rng(0)
    state = VehicleState(t=0.0, x=0.0, y=0.0, yaw=0.0, speed=1.0)
    for i in range(12):
        t = 10.0 + i * 0.25
        paused = 4 <= i < 7
        out.add(FrameResult(frame_id=i, t=t, image=np.zeros((8, 8, 3), np.uint8), segments=np.zeros((8, 8), np.int32),
                            p={"5s": np.zeros(1)}, grid=_grid(), labelling_paused=paused,
                            pause_reason="imu stale" if paused else ""))
        y = rng.integers(0, 2, 50).astype(np.int8)
        out.add(FrameMetrics(frame_id=i, t=t, environment="T1" if i < 6 else "T2", y=y,
                             p={"5s": np.clip(y * 0.6 + rng.random(50) * 0.5, 0, 1)}, auc={"5s": 0.8}))
    out.add(TerrainEvent(t=11.0, kind=EventKind.BUMPER, state=state))
    out.add(TerrainEvent(t=12.0, kind=EventKind.SLIP, state=state))
    assert out.events == [(11.0, "bumper"), (12.0, "slip")]
    assert [r for _t, r in out.paused] == ["imu stale"] * 3
    assert out.summary()["labelling_pauses"] == 1  # three paused frames in a row: one pause
    curves = out.roc_curves()["5s"]
    assert [c[0] for c in curves] == ["T1", "T2", "all"]
    assert [c[4] for c in curves] == [300, 300, 600]  # superpixels pooled per curve
    files = out.plot()
    assert [p.name for p in files] == ["fig7_auc_memory_5s.png", "roc_curves.png"] and all(
        p.stat().st_size for p in files
    )


def test_run_outputs_keep_the_latest_frame_times_only(tmp_path, monkeypatch):
    import onboard.report.outputs as outputs_module

    monkeypatch.setattr(outputs_module, "FRAME_TIMES_KEPT", 3)
    out = RunOutputs(tmp_path, ["5s"], video=False, fps=4.0)
    for i in range(6):
        out.add(FrameResult(frame_id=i, t=10.0 + i, image=np.zeros((8, 8, 3), np.uint8),
                            segments=np.zeros((8, 8), np.int32), p={"5s": np.zeros(1)}, grid=_grid(),
                            process_s=0.01 * (i + 1)))
    assert out.frames == 6
    assert list(out.process_s) == [0.04, 0.05, 0.06]  # the latest three frames' times
    assert out.summary()["frame_ms_median"] == 50.0


def test_run_outputs_pool_the_scores_and_keep_only_each_frames_aucs(tmp_path):
    from onboard.core.scoring import roc_auc

    out = RunOutputs(tmp_path, ["5s"], video=False, fps=4.0)
    rng = np.random.default_rng(1)
    ys, ps = [], []
    for i in range(40):
        y = rng.integers(0, 2, 200).astype(np.int8)
        p = 1 / (1 + np.exp(-(rng.normal(size=200) + y)))
        ys.append(y), ps.append(p)
        out.add(FrameMetrics(frame_id=i, t=float(i), environment=("T1", "T2", "T1")[i // 15], y=y, p={"5s": p},
                             auc={"5s": roc_auc(y, p)}))
    # the frames keep their AUCs, not their scores
    assert all(m.y.size == 0 and m.p["5s"].size == 0 for m in out.metrics)
    assert [m.auc["5s"] for m in out.metrics] == [roc_auc(y, p) for y, p in zip(ys, ps)]
    rows = {r["segment"]: r for r in out.summary()["rows"]}
    assert list(rows) == ["T1 out", "T2 out", "T1 back", "all"]
    cuts = {"T1 out": slice(0, 15), "T2 out": slice(15, 30), "T1 back": slice(30, 40), "all": slice(0, 40)}
    for label, cut in cuts.items():  # pooled over the segment's frames, as if every score were kept
        want = roc_auc(np.concatenate(ys[cut]), np.concatenate(ps[cut]))
        assert abs(rows[label]["pooled_auc"] - want) < 1e-3, label
    t1 = next(c for c in out.roc_curves()["5s"] if c[0] == "T1")  # both visits of T1 in one curve
    assert t1[4] == 25 * 200


def test_pauses_are_counted_as_the_live_monitor_counts_them(tmp_path):
    out = RunOutputs(tmp_path, ["5s"], video=False, fps=4.0)
    for i, paused in enumerate([True, True, False, True, False, False, True, True, True]):
        out.add(FrameResult(frame_id=i, t=float(i), image=np.zeros((8, 8, 3), np.uint8),
                            segments=np.zeros((8, 8), np.int32), p={"5s": np.zeros(1)}, grid=_grid(),
                            labelling_paused=paused))
    assert (out.summary()["labelling_pauses"], out.summary()["paused_frames"]) == (3, 6)


def test_pauses_close_together_share_a_label():
    spans = [PausedSpan(10.0, 10.0, "imu stale"), PausedSpan(10.8, 10.8, "bumper disconnected"),
             PausedSpan(11.6, 11.6, "imu stale"), PausedSpan(60.0, 62.0, "imu stale")]
    assert pause_labels(spans, min_gap_s=2.0) == [(10.8, "paused x3: imu stale; bumper disconnected"),
                                                  (61.0, "paused: imu stale")]


def test_figure_labels_neither_collide_nor_hide_behind_the_legend():
    t = [0.25 * i for i in range(480)]  # 120 s at 4 Hz
    spans = [PausedSpan(30.0, 30.0, "imu stale"), PausedSpan(30.8, 30.8, "bumper disconnected"),
             PausedSpan(112.0, 114.0, "wheels stale")]  # two pauses 0.8 s apart; one at the bottom right
    fig = draw_auc_figure("Fig. 7", t, [0.8] * len(t), [(40.0, "T2"), (80.0, "T3")], spans,
                          [(50.0, "bumper"), (70.0, "slip")])
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        [ax] = fig.axes
        labels = [x for x in ax.texts if x.get_text().startswith("paused")]
        assert [x.get_text() for x in labels] == ["paused x2: imu stale; bumper disconnected", "paused: wheels stale"]
        boxes = [x.get_window_extent(renderer) for x in ax.texts]
        assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
        legend = fig.legends[0].get_window_extent(renderer)
        assert not legend.overlaps(ax.get_window_extent(renderer))  # beside the axes, not on them
        assert not any(legend.overlaps(b) for b in boxes)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
