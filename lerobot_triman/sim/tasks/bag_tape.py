"""BagTape: L and O hold a bag open by its rims while R drops a roll of tape into it (the rules: `held_open`).

Success: the tape in the bag.
"""

from .held_open import HeldOpen


class BagTape(HeldOpen):
    task = "bag_tape"
    episode_s = 18.0
    paper_episode_s = 75.0
    description = "Hold the bag open with L and O, drop the tape into it with R"
    CONTAINER, ITEM, ITEM_MM = "bag", "tape", 36.0
    RIM_ARMS, ITEM_ARM = ("L", "O"), "R"
    GRASP, OPEN, PICK, INSERT = "grasp_bag", "open_bag", "pick_tape", "insert_tape"
