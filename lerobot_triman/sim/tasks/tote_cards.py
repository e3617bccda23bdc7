"""ToteCards: L and R hold a tote open by its rims while O puts a box of cards into it (the rules: `held_open`).

O picks the box up and brings it over the tote before it lowers it in; the tote may close once the box is in
(the operator lets go of L's rim as O finishes). Success: the box inside the tote, which was held open when it
went in.
"""

from .held_open import HeldOpen


class ToteCards(HeldOpen):
    task = "tote_cards"
    episode_s = 25.0
    paper_episode_s = 60.0
    description = "Hold the tote open with L and R, put the card box into it with O"
    CONTAINER, ITEM, ITEM_MM = "tote", "box", 40.0
    RIM_ARMS, ITEM_ARM = ("L", "R"), "O"
    GRASP, OPEN, PICK, INSERT = "grasp_tote", "open_tote", "pick_box", "insert_box"
