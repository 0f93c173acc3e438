"""Every TensorDict key of the project, in one place.

TorchRL's own names (``reward``, ``done``, ``terminated``, ``truncated``, ``next``) are used as TorchRL
defines them and are not repeated here.
"""

PIXELS = "pixels"  # uint8 [3, H, W], channels first
DEPTH = "depth"  # float32 [1, H, W], metric depth / far plane, in [0, 1]
IMU = "imu"  # float32 [10]: velocity xyz, acceleration xyz, quaternion w x y z
LATENT = "latent"  # float32 [32], the VAE posterior mean
STATE = "state"  # what the actor and the critic read
ACTION = "action"  # float32 [2]: (vy, vz) in [-1, 1]
FEATURES = "features"  # float32 [32]: a shared front's output, what the heads of SharedTrunkTD3Loss read

DISTANCE = "distance"  # float32 [1], m flown along x
OBSTACLES_PASSED = "obstacles_passed"  # int64 [1]
COLLISION = "collision"  # bool [1]
SIDE_COLLISION = "side_collision"  # bool [1]
COLLIDED_OBSTACLE = "collided_obstacle"  # int64 [1]: 1..9, 0 for the shell, -1 for none
SUCCESS = "success"  # bool [1]
ACTION_CLIPPED = "action_clipped"  # bool [1]

# frames rendered for fitting or checking the VAE (torchrl_vaenav.training.collect_frames)
NEXT_OBSTACLE = "next_obstacle"  # int64: id of the next obstacle ahead (0 when none is left)
AHEAD = "ahead_m"  # float32: distance from the UAV's centre to that obstacle's near face (m)

EVENTS = (DISTANCE, OBSTACLES_PASSED, COLLISION, SIDE_COLLISION, COLLIDED_OBSTACLE, SUCCESS, ACTION_CLIPPED)
