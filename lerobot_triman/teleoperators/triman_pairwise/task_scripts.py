"""The task scripts the scripted operator performs: per-arm motion segments and the dependencies between them.

A script is a list of `ScriptSegment`s in the order the operator performs them. Each segment moves its arms by a
pose change (J1..J6 in deg, the gripper in mm) from where they are: out and back (a reach) or out and stay (`hold`,
a support pose); a support (`until`) is annotated while its arms hold still; `after` lists the segments it needs
done first. `TASKS` has every task's script; `PAPER_STAGINGS` stages the paper's six for its operator (`PAPER`),
as the paper's Table I does (6-12 segments and predecessor relations), and `task_script` picks one.
"""

import dataclasses
from dataclasses import dataclass

from lerobot_triman.sim.choices import STAGINGS


@dataclass(frozen=True)
class ScriptSegment:
    id: str
    arms: tuple[str, ...]
    duration_s: float
    after: tuple[str, ...]
    label: str
    offset: tuple[float, ...]  # pose change at the motion's peak (deg x6, mm), from the arm's pose at its start
    hold: bool = False  # True: the arm stays at the peak (a support pose) instead of coming back
    arm_offsets: tuple[tuple[str, tuple[float, ...]], ...] = ()  # per-arm `offset` overrides (object layouts)
    until: str | None = None  # a support: the arms hold still from its predecessors' end until this segment's
    lead_s: float = 0.0  # starts this long (script time) before the previous motion ends: the hands overlap them
    with_previous: bool = False  # starts with the previous motion (a beat later): both hands at once

    def offset_of(self, arm: str) -> tuple[float, ...]:
        return dict(self.arm_offsets).get(arm, self.offset)


def seg(sid, arms, duration, after, label, offset, hold=False, **options) -> ScriptSegment:
    """A script segment; `offset` is every arm's pose change, or a dict arm -> its own; `options`: `until`,
    `lead_s`, `with_previous`."""
    per_arm = tuple(sorted((arm, tuple(o)) for arm, o in offset.items())) if isinstance(offset, dict) else ()
    first = offset[arms[0]] if per_arm else offset
    return ScriptSegment(sid, tuple(arms), duration, tuple(after), label, tuple(first), hold, per_arm, **options)


def mirrored(offset) -> dict[str, list[float]]:
    """L's pose change and R's mirror image of it (J1, J4 and J6 turn the other way), for L and R facing the
    same way side by side."""
    return {"L": list(offset), "R": [-v if j in (0, 3, 5) else v for j, v in enumerate(offset)]}


# Modelled on the paper's tasks: a support held by one or two arms while another works; fetches the interface
# serialises although nothing orders them.
TASKS = {
    "lid_eraser": [
        seg("lid", "O", 3.0, [], "O positions the lid", [25, 40, -35, 10, 25, 0, 45]),
        seg("eraser_l", "L", 2.0, [], "L picks up its eraser", [-30, 45, -45, 0, 20, 15, 40]),
        seg("eraser_r", "R", 2.0, [], "R picks up its eraser", [30, 45, -45, 0, 20, -15, 40]),
        seg("place_l", "L", 1.8, ["lid", "eraser_l"], "L places its eraser in the box", [10, 35, -40, 0, 30, 0, 35]),
        seg(
            "place_r",
            "R",
            1.8,
            ["lid", "eraser_r", "place_l"],
            "R places its eraser in the box",
            [-10, 35, -40, 0, 30, 0, 35],
        ),
        seg("close", "O", 2.0, ["place_l", "place_r"], "O closes the lid", [-20, 30, -25, 0, 20, 0, -3]),
    ],
    "bag_tape": [
        seg("grasp_bag", "LO", 2.2, [], "L and O grasp the bag rims", [15, 35, -30, 0, 20, 0, -3], hold=True),
        seg("open_bag", "LO", 2.5, ["grasp_bag"], "L and O pull the bag open", [-10, 10, -10, 0, 5, 0, 0], hold=True),
        seg("pick_tape", "R", 2.2, [], "R picks up the tape", [-25, 45, -40, 0, 25, 10, 40]),
        seg(
            "insert_tape",
            "R",
            2.0,
            ["open_bag", "pick_tape"],
            "R drops the tape into the bag",
            [10, 40, -35, 0, 30, 0, 30],
        ),
    ],
    "tray_wipe": [
        seg("lift_tray", "LO", 2.5, [], "L and O lift and hold the tray", [0, 30, -25, 0, 20, 0, -3], hold=True),
        seg("pick_towel", "R", 2.2, [], "R picks up the towel", [25, 45, -45, 0, 20, 0, 40]),
        seg("wipe", "R", 3.0, ["lift_tray", "pick_towel"], "R wipes the tray's underside", [0, 50, -30, 0, 35, 30, 5]),
        seg("lower_tray", "LO", 2.2, ["wipe"], "L and O lower the tray", [0, -30, 25, 0, -20, 0, 3], hold=True),
    ],
    # The paper's TrayWipe regime: the support (lift, then hold steady until R has wiped) is the critical path and
    # annotated, so retiming cannot shorten it; R's towel stream is independent of the lift and moves into it.
    "tray_hold": [
        seg("lift_tray", "LO", 2.5, [], "L and O lift the tray", [0, 30, -25, 0, 20, 0, -3], hold=True),
        seg("steady_tray", "LO", 0.0, ["lift_tray"], "L and O hold the tray steady", [0] * 7, until="wipe"),
        seg("pick_towel", "R", 2.2, [], "R picks up the towel", [25, 45, -45, 0, 20, 0, 40]),
        seg("fold_towel", "R", 1.6, ["pick_towel"], "R folds the towel", [-15, 10, -10, 0, 15, 40, 0]),
        seg(
            "wipe",
            "R",
            3.0,
            ["lift_tray", "fold_towel"],
            "R wipes the tray's underside",
            [0, 50, -30, 0, 35, 30, 5],
        ),
        seg("lower_tray", "LO", 2.2, ["steady_tray"], "L and O lower the tray", [0, -30, 25, 0, -20, 0, 3], hold=True),
    ],
    # The paper's other three, staged as its Table I (6-12 segments and predecessor relations each). TowelHang: O
    # fetches the hanger and holds it while L and R fold and lift the towel; L and R hang the towel on it, O takes
    # the hanger to the rear rail.
    "towel_hang": [
        seg(
            "grasp_towel",
            "LR",
            2.4,
            [],
            "L and R pinch the towel's corners",
            mirrored([19.4, 33.1, -15.3, 0, 20, 0, -3]),
            True,
        ),
        seg(
            "fold_towel",
            "LR",
            3.0,
            ["grasp_towel"],
            "L and R fold the towel and lift it",
            mirrored([13.9, 3.1, -22.7, 0, -5, 0, 0]),
            True,
        ),
        seg("pick_hanger", "O", 2.2, [], "O takes the hanger off its stand", [-71.0, 27.1, -7.3, 0, 20, 0, 25]),
        seg("carry_hanger", "O", 2.0, ["pick_hanger"], "O holds the hanger up", [0, 23.8, -12.1, 0, 10, 0, 0], True),
        seg(
            "hold_hanger",
            "O",
            0.0,
            ["carry_hanger", "fold_towel"],
            "O holds the hanger still",
            [0] * 7,
            until="smooth_towel",
        ),
        seg(
            "hang_towel",
            "LR",
            2.6,
            ["fold_towel", "carry_hanger"],
            "L and R hang the towel on the hanger",
            mirrored([-6.7, 18.9, -20.0, 0, 5, 0, 9.5]),
        ),
        seg(
            "smooth_towel",
            "L",
            2.6,
            ["hang_towel"],
            "L smooths the towel on the hanger",
            [-4.6, 22.5, -23.3, 0, 5, 0, 0],
        ),
        seg(
            "hang_on_rail",
            "O",
            2.4,
            ["smooth_towel", "hold_hanger"],
            "O hangs the hanger on the rear rail",
            [71.2, -22.6, 5.2, 0, 0, 0, 25],
        ),
    ],
    # BinTowel: L takes a towel out of the white bin while R picks up its own; they lift and fold them while O
    # stages the green bin on the white one (once it is empty); both towels go into the green bin.
    "bin_towel": [
        seg(
            "take_towels",
            "LR",
            2.8,
            [],
            "L empties the white bin, R picks up a towel",
            {"L": [37.4, 65.9, -55, 0, 20, 0, 25], "R": [41.5, 27.1, -7.3, 0, 20, 0, 25]},
        ),
        seg(
            "lift_towels",
            "LR",
            2.0,
            ["take_towels"],
            "L and R lift the towels",
            mirrored([-20.6, 12.3, -23.9, 0, 0, 0, 0]),
            True,
        ),
        seg(
            "fold_towels",
            "LR",
            2.4,
            ["lift_towels"],
            "L and R fold the towels",
            mirrored([9.7, 3.3, -6.6, 0, 0, 60, 0]),
            True,
        ),
        seg(
            "square_towels",
            "LR",
            2.0,
            ["fold_towels"],
            "L and R square the folded towels",
            mirrored([2.5, 0.7, 1.3, 0, 0, 0, 0]),
            True,
        ),
        seg("pick_green", "O", 2.0, [], "O picks up the green bin", [64.9, 26.1, -6.2, 0, 20, 0, 44]),
        seg("carry_green", "O", 1.6, ["pick_green"], "O carries the green bin", [0, 24.9, -27.6, 0, 10, 0, 0], True),
        seg(
            "stage_green",
            "O",
            1.6,
            ["carry_green", "take_towels"],
            "O sets the green bin on the white one",
            [0, 6, -2.1, 0, 10, 0, 44],
        ),
        seg(
            "drop_towels",
            "LR",
            2.2,
            ["square_towels", "stage_green"],
            "L and R drop the towels into the green bin",
            mirrored([42.7, 35.1, -22.9, 0, 15, 0, 25]),
        ),
    ],
    # ToteCards: L and R hold the tote open (R until the box is in) while O fetches the card box and inserts it;
    # the operator lets go of L's rim as O finishes, before the box is in: the raw overlap breaks an order the task
    # requires, which DATS restores.
    "tote_cards": [
        seg(
            "grasp_tote",
            "LR",
            2.4,
            [],
            "L and R pinch the tote's rims",
            mirrored([25.4, 49.5, -47.7, 0, 20, 0, -3]),
            True,
        ),
        seg(
            "open_tote",
            "LR",
            2.0,
            ["grasp_tote"],
            "L and R pull the tote open",
            mirrored([-6.1, -3.9, 1.9, 0, 0, 0, 0]),
            True,
        ),
        seg("hold_tote", "R", 0.0, ["open_tote"], "R holds the tote open", [0] * 7, until="insert_box"),
        seg("pick_box", "O", 2.4, [], "O picks up the card box", [-51.7, 32.7, -13.1, 0, 20, 0, 37.5]),
        seg("carry_box", "O", 2.2, ["pick_box"], "O brings the box over the tote", [0, 26.5, -34.7, 0, 10, 0, 0], True),
        seg(
            "insert_box",
            "O",
            2.0,
            ["carry_box", "open_tote"],
            "O puts the box into the tote",
            [0, 4.3, 4.1, 0, 10, 0, 37.5],
        ),
        seg(
            "release_tote",
            "L",
            1.6,
            ["insert_box", "hold_tote"],
            "L lets go of its rim",
            [-7.7, -15.1, 9.5, 0, 0, 0, 30],
            lead_s=0.3,
        ),
    ],
}

# The paper's staging of its six tasks (its Table I: 6-12 segments and direct predecessor relations). The contacts
# are where the scripts above put them; what changes is how the operator gets there: in more steps, both hands at
# once where a person would, and only the supports the paper keeps (TrayWipe's, ToteCards' R).
PAPER_STAGINGS = {
    # Every motion of these stagings leaves a trace a memoryless policy can see (a grasp or a release, a moved
    # object, or the pose it ends in: `hold`), so no observation recurs once a segment is done. Each lets the
    # paper's operator (`PAPER`, `keep_going`) go on with the hand that keeps its leader at the one switch where an
    # independent stream starts: a short adjustment of that arm, which the other arm's first motion joins once its
    # leader is re-aligned. No arm is idle for a whole chunk there, and the motions either side of the switch stay
    # more than 2 s apart or overlap (not an eligible pair).
    # TowelHang: as `TASKS`' (O's slower), with R pulling its corner taut as O goes for the hanger, and no annotated
    # hanger hold: O holds it between its segments (the inactive-arm hold), the rail waiting for the smoothing (the
    # paper's BagTape aperture).
    "towel_hang": [
        *TASKS["towel_hang"][:2],
        seg("tug_corner", "R", 1.2, ["fold_towel"], "R pulls its corner taut", [0, 3, -3, 0, 2, 0, 0], True),
        seg(
            "pick_hanger",
            "O",
            2.6,
            [],
            "O takes the hanger off its stand",
            [-71.0, 27.1, -7.3, 0, 20, 0, 25],
            with_previous=True,
        ),
        dataclasses.replace(TASKS["towel_hang"][3], duration_s=2.6),
        seg(
            "hang_towel",
            "LR",
            2.6,
            ["fold_towel", "tug_corner", "carry_hanger"],
            "L and R hang the towel on the hanger",
            mirrored([-6.7, 18.9, -20.0, 0, 5, 0, 9.5]),
        ),
        dataclasses.replace(TASKS["towel_hang"][6], hold=True, label="L smooths the towel down on the hanger"),
        seg(
            "hang_on_rail",
            "O",
            2.4,
            ["smooth_towel"],
            "O hangs the hanger on the rear rail",
            [71.2, -22.6, 5.2, 0, 0, 0, 25],
        ),
    ],
    # BinTowel: as `TASKS`' (O's slower), with L patting its folded towel flat as O goes for the green bin.
    "bin_towel": [
        *TASKS["bin_towel"][:4],
        seg("pat_towel", "L", 1.2, ["square_towels"], "L pats its towel flat", [0, 3, -3, 0, 2, 0, 0], True),
        dataclasses.replace(TASKS["bin_towel"][4], duration_s=2.4, with_previous=True),
        *(dataclasses.replace(s, duration_s=2.0) for s in TASKS["bin_towel"][5:7]),
        dataclasses.replace(TASKS["bin_towel"][7], after=("square_towels", "pat_towel", "stage_green")),
    ],
    # ToteCards: as `TASKS`', with L tugging its rim as O goes for the card box.
    "tote_cards": [
        *TASKS["tote_cards"][:3],
        seg("tug_rim", "L", 1.2, ["open_tote"], "L tugs its rim", [0, -3, 3, 0, -2, 0, 0], True),
        dataclasses.replace(TASKS["tote_cards"][3], with_previous=True),
        *TASKS["tote_cards"][4:],
    ],
    # BagTape: L and O take the bag up and open it in six steps, L tugs its rim as R goes for the tape; R's tape
    # needs nothing from them until it goes over the bag's mouth, so retiming moves its pick into theirs.
    "bag_tape": [
        seg("reach_rims", "LO", 2.0, [], "L and O reach for the bag's rims", [10, 25, -20, 0, 15, 0, 0], True),
        seg("grasp_bag", "LO", 1.6, ["reach_rims"], "L and O pinch the rims", [5, 10, -10, 0, 5, 0, -3], True),
        seg("lift_bag", "LO", 1.6, ["grasp_bag"], "L and O lift the bag", [0, -4, 4, 0, 0, 0, 0], True),
        seg("shake_bag", "LO", 1.8, ["lift_bag"], "L and O shake the bag out", [0, 3, -3, 0, 0, 0, 0], True),
        seg("open_bag", "LO", 2.2, ["shake_bag"], "L and O pull the bag open", [-10, 10, -10, 0, 5, 0, 0], True),
        seg("widen_bag", "LO", 1.6, ["open_bag"], "L and O square the bag's mouth", [-1, 1, -1, 0, 0, 0, 0], True),
        seg("tug_rim", "L", 1.2, ["widen_bag"], "L tugs its rim taut", [0, -2, 2, 0, -1, 0, 0], True),
        seg("pick_tape", "R", 2.2, [], "R picks up the tape", [-25, 45, -40, 0, 25, 10, 40], with_previous=True),
        seg(
            "lift_tape",
            "R",
            1.8,
            ["pick_tape", "tug_rim"],
            "R brings the tape over the bag",
            [10, 20, -15, 0, 10, 0, 0],
            True,
        ),
        seg("insert_tape", "R", 2.0, ["lift_tape"], "R drops the tape into the bag", [0, 20, -20, 0, 20, 0, 30]),
    ],
    # LidEraser: L and R pick up their erasers together and lift them; L turns its eraser over as O reaches for
    # the lid, opens it and draws back; L and R place the erasers together; O closes the lid.
    "lid_eraser": [
        seg("eraser_l", "L", 2.0, [], "L picks up its eraser", [-30, 45, -45, 0, 20, 15, 40]),
        seg("eraser_r", "R", 2.0, [], "R picks up its eraser", [30, 45, -45, 0, 20, -15, 40], with_previous=True),
        seg(
            "lift_erasers",
            "LR",
            1.2,
            ["eraser_l", "eraser_r"],
            "L and R lift the erasers",
            mirrored([0, 10, -10, 0, 5, 0, 0]),
            True,
        ),
        seg("turn_eraser", "L", 1.2, ["lift_erasers"], "L turns its eraser over", [0, 0, 0, 0, 0, 30, 0], True),
        seg("reach_lid", "O", 1.6, [], "O reaches for the lid", [15, 25, -20, 5, 15, 0, 20], True, with_previous=True),
        seg("lid", "O", 2.4, ["reach_lid"], "O opens the lid", [10, 15, -15, 5, 10, 0, 25]),
        seg("retreat", "O", 1.6, ["lid"], "O draws back", [-15, -25, 20, -5, -15, 0, -20], True),
        seg(
            "place_l",
            "L",
            2.6,
            ["turn_eraser", "retreat"],
            "L places its eraser",
            [10, 25, -30, 0, 25, 0, 35],
        ),
        seg(
            "place_r",
            "R",
            2.6,
            ["lift_erasers", "retreat"],
            "R places its eraser",
            [-10, 25, -30, 0, 25, 0, 35],
            with_previous=True,
        ),
        seg("close", "O", 3.0, ["place_l", "place_r"], "O closes the lid", [-20, 30, -25, 0, 20, 0, -3]),
    ],
    # TrayWipe: L and O lift the tray, L settles its grip, and they hold it steady (the support, on
    # the critical path) while R picks up the towel, folds it twice and wipes; nothing ties the towel to the lift.
    "tray_hold": [
        seg("lift_tray", "LO", 2.5, [], "L and O lift the tray", [0, 30, -25, 0, 20, 0, -3], hold=True),
        seg("settle_grip", "L", 1.2, ["lift_tray"], "L settles its grip", [0, 2, -2, 0, 1, 0, 0], True),
        seg("steady_tray", "LO", 0.0, ["settle_grip"], "L and O hold the tray steady", [0] * 7, until="wipe"),
        seg("pick_towel", "R", 2.2, [], "R picks up the towel", [25, 45, -45, 0, 20, 0, 40], with_previous=True),
        seg("fold_towel", "R", 1.6, ["pick_towel"], "R folds the towel", [-15, 10, -10, 0, 15, 40, 0], True),
        seg("pad_towel", "R", 1.6, ["fold_towel"], "R folds it into a pad", [10, -5, 5, 0, -10, -30, 0], True),
        seg(
            "wipe",
            "R",
            3.0,
            ["settle_grip", "pad_towel"],
            "R wipes the tray's underside",
            [0, 50, -30, 0, 35, 30, 5],
        ),
    ],
}


def task_script(task: str, staging: str = "task") -> list[ScriptSegment]:
    """The script of `task` in `staging`: "task" (`TASKS`) or "paper" (`PAPER_STAGINGS`, else the task's own)."""
    if task not in TASKS:
        raise ValueError(f"unknown task script '{task}': one of {sorted(TASKS)}")
    if staging not in STAGINGS:
        raise ValueError(f"staging must be one of {', '.join(STAGINGS)}, got {staging!r}")
    return PAPER_STAGINGS.get(task, TASKS[task]) if staging == "paper" else TASKS[task]
