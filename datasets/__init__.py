"""Loaders for real recorded data (the YCOR frames) and where to find it (``datasets.paths``)."""
