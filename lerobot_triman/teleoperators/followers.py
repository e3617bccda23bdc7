"""The `triman_piper` connected in this process, as a teleoperator beside it sees it (stock lerobot-record and
lerobot-teleoperate create the robot beside the teleoperator). The robot module is imported on first use: its sim
backend imports this package's task scripts."""


def follower_robot():
    """The most recently connected `triman_piper` of this process, or None."""
    from lerobot_triman.robots.triman_piper.triman_piper import connected_robot

    return connected_robot()


def followers_engaged() -> bool:
    """Whether every arm of the `triman_piper` connected in this process follows its commands normally (True if
    none is): a scripted operator holds still until then, as a person holds the leaders still."""
    robot = follower_robot()
    return robot is None or all(robot.engaged.values())
