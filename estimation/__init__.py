"""State estimation: the Kalman estimator of speed and pose (filterpy), the wheel-slip ratio and
its 1-second rule, bumper events, and the vehicle state they share. Knows nothing of images or
learning."""
