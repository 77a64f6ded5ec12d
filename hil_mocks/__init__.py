"""Device emulators that speak the real wire protocols, fault injection, and the simulated vehicle.

Serial devices live on pseudo-terminals (:mod:`hil_mocks.pty_device`,
:mod:`hil_mocks.serial_emulators`); the wheel-encoder ECU on any python-can bus
(:mod:`hil_mocks.encoder_ecu`); scripted inputs in :mod:`hil_mocks.signals`; fault schedules in
:mod:`hil_mocks.faults`; the terrain world and the vehicle in :mod:`hil_mocks.world` and
:mod:`hil_mocks.vehicle`. ``python -m hil_mocks`` (:mod:`hil_mocks.hil`) serves the simulated
vehicle's devices from a process of its own. ``drivers`` never imports this package.
"""
