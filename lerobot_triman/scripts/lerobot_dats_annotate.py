"""lerobot-dats-annotate: propose DATS annotations for recorded episodes, for a person to review.

    lerobot-dats-annotate --repo-id me/raw [--root DIR]            # segments from the commands, recorded order
    lerobot-dats-annotate --repo-id me/raw --like 3                # structure from reviewed episode 3
    lerobot-dats-annotate --repo-id me/raw --template lid.json     # structure from a task template
    lerobot-dats-annotate --repo-id me/raw --vlm.api_base http://localhost:8000/v1   # labels and edges by a VLM
    lerobot-dats-annotate --repo-id me/edited --carry-from OLD/meta/dats/annotations.jsonl

Proposed lines go into the dataset's sidecar (meta/dats/annotations.jsonl) with "status": "proposed"; lines a
person has reviewed are never touched, and earlier proposals are kept unless --overwrite-proposed. Nothing else
in the dataset changes. lerobot-dats schedules proposed lines only with --accept-proposed.

Exit codes: 0 done, 2 bad input (every problem is printed; nothing is written).
"""

import argparse
import sys
from pathlib import Path

from lerobot_triman.processors.annotate.activity import Thresholds
from lerobot_triman.processors.annotate.grouping import Coupling
from lerobot_triman.processors.annotate.vlm import VlmSettings
from lerobot_triman.scripts.lerobot_dats import EXIT_BAD_INPUT, UsageError, doc_parser


def build_parser() -> argparse.ArgumentParser:
    p = doc_parser("lerobot-dats-annotate", __doc__)
    p.add_argument("--repo-id", required=True, help="the LeRobotDataset to annotate")
    p.add_argument("--root", type=Path, help="local dataset root (default: resolve the repo id like LeRobot)")
    p.add_argument("--episodes", help="episodes to propose for, e.g. 0,2,5 (default: all)")
    p.add_argument("--arm-map", help="JSON file, or ARM=PREFIX,... (default: L=left_,R=right_,O=aux_)")
    p.add_argument("--output", type=Path, help="sidecar to write (default: <root>/meta/dats/annotations.jsonl)")
    structure = p.add_mutually_exclusive_group()
    structure.add_argument(
        "--template", type=Path, help="task template JSON (default: meta/dats/templates/*.json by task)"
    )
    structure.add_argument("--like", type=int, metavar="EPISODE", help="take the structure from this reviewed episode")
    p.add_argument("--save-template", type=Path, help="with --like: also write the template to this file")
    p.add_argument("--overwrite-proposed", action="store_true", help="replace earlier proposed lines")
    p.add_argument("--carry-from", type=Path, help="sidecar of this dataset before an edit: carry its lines over")
    p.add_argument("--settle-deg", type=float, default=Thresholds.settle_deg, help="a joint at rest stays within, deg")
    p.add_argument("--settle-mm", type=float, default=Thresholds.settle_mm, help="a gripper at rest stays within, mm")
    p.add_argument("--min-rest-s", type=float, default=Thresholds.min_rest_s, help="shortest rest between motions, s")
    p.add_argument("--move-deg-s", type=float, default=Thresholds.move_deg_s, help="a motion reaches this speed, deg/s")
    p.add_argument(
        "--rest-deg-s", type=float, default=Thresholds.rest_deg_s, help="slower is rest (a sagging hand), deg/s"
    )
    p.add_argument(
        "--couple-tolerance-s",
        type=float,
        default=Coupling.tolerance_s,
        help="largest gap between the cores (middle 80%% of the path) of one multi-arm segment's motions, s",
    )
    p.add_argument(
        "--couple-overlap", type=float, default=Coupling.min_overlap, help="overlap/union of one multi-arm segment"
    )
    p.add_argument("--vlm.api_base", dest="vlm_api_base", help="OpenAI-compatible endpoint for labels and edges")
    p.add_argument("--vlm.model_id", dest="vlm_model_id", default=VlmSettings.model_id)
    p.add_argument("--vlm.api_key", dest="vlm_api_key", default=VlmSettings.api_key)
    p.add_argument("--vlm.frames_per_second", dest="vlm_fps", type=float, default=VlmSettings.frames_per_second)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # Imported once the arguments are parsed: `--help` and argument errors do not wait for torch and LeRobot.
    from lerobot_triman.processors.annotate.recordings import RecordingError
    from lerobot_triman.processors.annotate.sidecar_file import SidecarFileError
    from lerobot_triman.processors.annotate.templates import TemplateError
    from lerobot_triman.processors.dats.source import SourceError
    from lerobot_triman.scripts.annotate_pipeline import run

    try:
        return run(args)
    except (UsageError, SourceError, RecordingError, SidecarFileError, TemplateError) as exc:
        print(f"lerobot-dats-annotate: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
