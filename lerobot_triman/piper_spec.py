"""Facts of the AgileX Piper arm shared by the robot and its simulator. Joints in degrees, gripper in millimetres."""

JOINTS = tuple(f"joint_{i}.pos" for i in range(1, 7))
GRIPPER = "gripper.pos"
FEATURES = (*JOINTS, GRIPPER)

# The documented ranges.
LIMITS = {
    "joint_1.pos": (-150.0, 150.0),
    "joint_2.pos": (0.0, 180.0),
    "joint_3.pos": (-170.0, 0.0),
    "joint_4.pos": (-100.0, 100.0),
    "joint_5.pos": (-70.0, 70.0),
    "joint_6.pos": (-120.0, 120.0),
    GRIPPER: (0.0, 70.0),
}

# The folded pose resting on the mechanical stops (J2 at its lower, J3 at its upper limit), where a Piper can lose
# torque without falling: where `disconnect_mode=rest` goes before disabling the motors.
REST_POSE = {
    "joint_1.pos": 0.0,
    "joint_2.pos": 0.0,
    "joint_3.pos": 0.0,
    "joint_4.pos": 0.0,
    "joint_5.pos": 0.0,
    "joint_6.pos": 0.0,
    GRIPPER: 0.0,
}
