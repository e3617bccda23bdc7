"""What a Piper on one CAN interface says while nobody commands it: which frames it sends, how often, its firmware.

A follower broadcasts status (0x2A1), joint (0x2A5-0x2A7), gripper (0x2A8) and driver (0x261-0x266) feedback; a
leader (MasterSlaveConfig(0xFA) and a power cycle) sends only control frames, 0x151, 0x155-0x157 and 0x159
(AgileX's double_piper.MD 2.1). piper_sdk opens its socket without local loopback, and nothing here sends control
frames, so a control frame piper_sdk has read came from another node on the bus.
"""


def heard_control_frames(sdk) -> bool:
    """Some node on the bus sent joint (0x155-0x157) or mode (0x151) control frames since `sdk` was opened."""
    return bool(sdk.GetArmJointCtrl().time_stamp or sdk.GetArmModeCtrl().time_stamp)
