"""Running as a vehicle service: systemd, device health, start-up checks, the heap.

``systemd`` holds exit codes, stop signals, the watchdog and checkpoints, ``health`` follows
each device's state for the console, ``supervisor`` turns that into watchdog pings and exits,
``preflight`` opens the devices before a run, ``malloc_tuning`` bounds glibc's heap.
"""
