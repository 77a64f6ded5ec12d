"""The feed core: messages in, traversability maps out, the same live, replayed or simulated.

``pipeline`` dispatches each message to the estimator, the footprint labeller and the learners;
``learner`` wraps the classifiers a pipeline learns with; ``fleet_prior`` is the frozen
long-term memory; ``model_io`` reads and writes model files; ``camera_setup`` and ``wiring``
build the camera model, drivers and pipeline a configuration describes.
"""
