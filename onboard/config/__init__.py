"""The vehicle's configuration: one TOML file, its sections as frozen dataclasses.

``vehicle`` holds :class:`~onboard.config.vehicle.Config` and its sections, ``loader`` reads a
file into them (each field's range, unit and doc in its dataclass metadata), ``legacy`` accepts
the older key names, ``variants`` parses the ``section.key=value`` overrides of benchmarks and
fleet replays. Nothing here imports another ``onboard`` room.
"""
