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

# A folded, resting pose: where the simulator starts and where `disconnect_mode=rest` goes.
REST_POSE = {
    "joint_1.pos": 0.0,
    "joint_2.pos": 10.0,
    "joint_3.pos": -20.0,
    "joint_4.pos": 0.0,
    "joint_5.pos": -15.0,
    "joint_6.pos": 0.0,
    GRIPPER: 5.0,
}
