"""Recordings: MCAP files with Foxglove schemas, written live and read back for replay.

``recorder`` writes a session, ``schemas`` and ``sinks`` describe and fan out its channels,
``source`` reads a recording's inputs back (checked), ``ros2`` exports rosbag2 and reads a
team's bags.
"""
