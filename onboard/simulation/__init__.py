"""The simulated drive: the simulated vehicle (``hil_mocks``) speaking its wire protocols to the
real drivers, and the scene it drives through. ``drive`` is the one entry point."""
