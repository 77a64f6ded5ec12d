"""What the runtime's worker computes for a frame ahead of the pipeline: its superpixels, features,
adjacency and look-alikes (:func:`presegment`), on a thread (:mod:`onboard.run.runtime`) or in a
process of its own (:mod:`onboard.run.presegment_process`)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from drivers.messages import CameraFrame
from onboard.core.frames import SegmentedFrame
from onboard.recording.jpeg import decode_jpeg
from onboard.recording.recorder import quantize_t

__all__ = ["Ahead", "as_replayed", "presegment"]


@dataclass(frozen=True, slots=True, eq=False)
class Ahead:
    """What the worker computed for a frame: the frame as the pipeline is fed it, with its
    superpixels and features."""

    segmented: SegmentedFrame


def as_replayed(frame: CameraFrame, jpeg: bytes) -> CameraFrame:
    """``frame`` as replay reads it back when its image was recorded as ``jpeg``."""
    return dataclasses.replace(frame, t_host=quantize_t(frame.t_host), image=decode_jpeg(jpeg))


def presegment(pipeline: Any, frame: CameraFrame, jpeg: bytes | None = None) -> Ahead:
    """``frame`` as :func:`onboard.run.runtime.process` will feed it, with its superpixels and their features: the
    frame itself, or with ``jpeg`` (the frame's image as the recorder wrote it) the JPEG round
    trip, what replay reads back."""
    pipeline.check_image(frame)  # a bad frame is left to the pipeline, which says what is wrong
    if jpeg is not None:
        frame = as_replayed(frame, jpeg)
    segments = pipeline.segment(frame.image)
    features = pipeline.features(frame.image, segments)
    return Ahead(SegmentedFrame(frame, segments, features, pipeline.adjacency(segments, len(features.hist)),
                                pipeline.look_alikes(features)))
