"""What a session leaves for people: scoring against ground truth, figures, tables, the video.

``evaluation`` scores maps against a frame's truth (simulation and labelled replays only),
``outputs`` writes a run's figures, video, model and summary, ``figures``, ``tables`` and
``views`` draw them.
"""
