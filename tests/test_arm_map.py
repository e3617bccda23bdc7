"""Assigning dataset features to arms."""

import pytest

from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP, ArmMap, assign_arms

from .conftest import STATE_NAMES, tri_arm_features


def test_default_map_splits_state_action_and_cameras_by_prefix():
    features = tri_arm_features(
        extra={
            "observation.images.scene": {"dtype": "video", "shape": (24, 32, 3), "names": None},
            "teleop.mode": {"dtype": "int64", "shape": (1,), "names": None},
            "timestamp": {"dtype": "float32", "shape": (1,), "names": None},
        }
    )
    arms = assign_arms(features, DEFAULT_ARM_MAP)
    expected = ["L"] * 7 + ["R"] * 7 + ["O"] * 7
    assert arms.vectors["observation.state"] == expected and arms.vectors["action"] == expected
    assert arms.cameras == {
        "observation.images.left_wrist": "L",
        "observation.images.right_wrist": "R",
        "observation.images.aux_wrist": "O",
        "observation.images.scene": None,
    }
    assert arms.unmapped == ["observation.images.scene", "teleop.mode"]


def test_bimanual_dataset_with_other_prefixes_from_the_cli_form():
    features = {
        "observation.state": {
            "dtype": "float32",
            "shape": (3,),
            "names": {"motors": ["l_a", "r_a", "speed"]},
        },
        "observation.images.cam_left_wrist": {"dtype": "video", "shape": (8, 8, 3), "names": None},
    }
    arm_map = ArmMap.from_spec("L=l_,L=cam_left,R=r_")
    arms = assign_arms(features, arm_map)
    assert arm_map.arms == ("L", "R")
    assert arms.vectors["observation.state"] == ["L", "R", None]
    assert arms.cameras["observation.images.cam_left_wrist"] == "L"
    assert arms.unmapped == ["observation.state[speed]"]


def test_explicit_feature_entries_win():
    arm_map = ArmMap.from_json({"arms": {"L": ["left_"], "O": ["aux_"]}, "features": {"observation.images.top": "O"}})
    arms = assign_arms({"observation.images.top": {"dtype": "video", "shape": (8, 8, 3)}}, arm_map)
    assert arms.cameras == {"observation.images.top": "O"} and arms.unmapped == []


def test_longest_prefix_wins():
    assert ArmMap.from_spec("L=left_,O=left_aux_").arm_of_name("left_aux_joint") == "O"


@pytest.mark.parametrize("spec", ["L", "L=", "=left_"])
def test_malformed_cli_form(spec):
    with pytest.raises(ValueError, match="ARM=PREFIX"):
        ArmMap.from_spec(spec)


def test_malformed_json():
    with pytest.raises(ValueError, match="features"):
        ArmMap.from_json({"arms": {"L": ["left_"]}, "features": {"x": "Q"}})


def test_state_names_match_the_robot_naming():
    assert STATE_NAMES[0] == "left_joint_1.pos" and STATE_NAMES[-1] == "aux_gripper.pos"
