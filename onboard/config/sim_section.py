"""``[sim]``: the simulated drive (``python -m onboard sim``, the embedded default) and its emulated
devices (its own module: ``onboard.config.vehicle`` holds the vehicle's sections)."""
from __future__ import annotations

from dataclasses import dataclass, field

from drivers.settings import check_settings

__all__ = ["SimSection"]


@dataclass(frozen=True)
class SimSection:
    """The simulated drive (the embedded default) and its emulated devices' rates."""

    env_length_m: float = field(default=28.0, metadata={"range": (5.5, 1000.0), "unit": "m",
                                                        "doc": "each environment T1, T2, T3"})
    speed_mps: float = field(default=1.5, metadata={"range": (0.1, 10.0), "unit": "m/s"})
    camera_fps: float = field(default=4.0, metadata={"range": (0.1, 60.0), "unit": "Hz"})
    max_duration_s: float = field(default=170.0, metadata={"range": (1.0, 86_400.0), "unit": "s"})
    seed: int = field(default=0, metadata={"range": (0, 2**32 - 1),
                                           "doc": "the world's layout, the textures' YCOR patches, the noise"})
    route: str = field(default="T1,T2,T3", metadata={
        "doc": "the environments' order (each at most once) or \"shuffle\" (an order drawn from the seed)"})
    faults: bool = True  # IMU stall, bumper unplug, CAN garbage
    gnss: bool = True
    imu_rate_hz: float = field(default=100.0, metadata={"range": (1.0, 1000.0), "unit": "Hz"})
    gnss_rate_hz: float = field(default=5.0, metadata={"range": (0.1, 50.0), "unit": "Hz"})
    can_rate_hz: float = field(default=50.0, metadata={"range": (1.0, 1000.0), "unit": "Hz",
                                                       "doc": "the simulated encoder ECU's frame rate"})
    # the harder drive (docs/onboard.md, "The harder drive"): events that are wrong, as a real
    # robot's often are (a branch brushing the bumper labels the clear ground ahead an obstacle)
    bumper_brushes_per_min: float = field(default=0.0, metadata={
        "range": (0.0, 600.0), "unit": "1/min", "doc": "spurious bumper closures a minute (0: none)"})
    textures: str = field(default="train", metadata={
        "choices": ("train", "tune"), "doc": "the YCOR split the terrain textures are cut from"})
    robot: str = field(default="car", metadata={
        "choices": ("car", "small-diff"),
        "doc": "the simulated robot (sim --robot also sets its body, camera and devices: onboard.simulation.robots)"})

    def __post_init__(self) -> None:
        check_settings(self)
        names = [part.strip() for part in self.route.split(",")]
        if self.route.strip() != "shuffle" and (len(set(names)) != len(names) or not set(names) <= {"T1", "T2", "T3"}):
            raise ValueError(f"route must be 'shuffle' or distinct names of T1, T2, T3 separated by commas, "
                             f"got {self.route!r}")
