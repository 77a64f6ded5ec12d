"""A session: the runtime's threads around the pipeline, live or from a recording.

``runtime`` runs the worker and pipeline threads between the devices and the outputs,
``session`` starts and finishes a live session (devices, recorder, service), ``replay`` feeds a
recording or a team's bag through a fresh pipeline.
"""
