"""Interpreting camera frames: superpixels, colour and texture features and descriptors, the
projection, label spreading and smoothing, camera geometry, footprint projection, the memory
window, the grid and the evidence map, overlays.

Submodules are imported explicitly (``from perception.superpixels import segment``) so that light
users do not pay for torch/Kornia/OpenCV imports they do not need.
"""
