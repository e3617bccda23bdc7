"""The module LeRobot's plugin discovery imports (`register_third_party_plugins`): importing it registers every
robot, teleoperator, camera, policy and env type of lerobot-triman with LeRobot's config registries."""

import lerobot_triman.envs
import lerobot_triman.policies
import lerobot_triman.robots
import lerobot_triman.teleoperators  # noqa: F401
