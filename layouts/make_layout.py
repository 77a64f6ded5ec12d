"""Writes ``layouts/inbc.json``, the Foxglove layout of a recording or live run (foxglove-sdk's
programmatic layouts): camera and overlay, a 3D view with the traversability grid, the vehicle
and its footprint, the pose and the path driven, the AUC of each memory over time, and the log.

    python layouts/make_layout.py        # then in Foxglove: Layouts > Import from file
"""
from __future__ import annotations

from pathlib import Path

import foxglove.layouts as fl

MEMORIES = ("5s", "100s")  # the default learners' names (config [learner] memories)


def layout() -> fl.Layout:
    camera = fl.ImagePanel(title="camera", config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic="/camera", calibration_topic="/camera/calibration")))
    overlay = fl.ImagePanel(title="traversability overlay", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic="/overlay")))
    world = fl.ThreeDeePanel(title="grid and path", config=fl.ThreeDeeConfig(
        follow_tf="base_link", fixed_frame="odom", follow_mode="follow-heading",
        topics={
            "/traversability/grid": fl.BaseRendererGridTopicSettings(visible=True, color_mode="rgba-fields"),
            "/path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.1),
            "/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow"),
            "/vehicle": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/camera": fl.BaseRendererImageTopicSettings(visible=False),
        }))
    auc = fl.PlotPanel(title="ROC AUC per frame", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f'/metrics.auc[:]{{memory=="{m}"}}.value', label=f"memory {m}", enabled=True)
               for m in MEMORIES],
        min_y_value=0.0, max_y_value=1.0, show_legend=True, y_axis_label="AUC"))
    log = fl.LogPanel(title="events, device links, labelling pauses", config=fl.LogConfig(topic_to_render="/log"))
    return fl.Layout(content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=fl.SplitContainer(direction="column", items=[
                fl.SplitItem(content=camera), fl.SplitItem(content=overlay)])),
            fl.SplitItem(proportion=1.2, content=world)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=auc), fl.SplitItem(content=log)])),
    ]))


if __name__ == "__main__":
    import json

    path = Path(__file__).with_name("inbc.json")
    path.write_text(json.dumps(json.loads(layout().to_json()), indent=1) + "\n")
    print(path)
