# Pose of the small differential-drive robot's camera in the base frame (on the ground under the
# wheel axle, x forward, y left, z up), as calibration/defaults/sim_extrinsics.yaml for the car:
# 0.5 m high, 0.2 m ahead of the axle, pitched down 17 degrees: the optical axis meets the ground
# about 1.8 m ahead and the bottom image row about 0.65 m ahead.
format: inbc-extrinsics/1
parent_frame: base
child_frame: camera
translation: {x: 0.2, y: 0.0, z: 0.5}
rotation_rpy_deg: {roll: 0.0, pitch: 17.0, yaw: 0.0}
