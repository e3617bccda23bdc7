"""lerobot-triman-sim-demos: N scripted pairwise demonstrations of a simulated task, as a LeRobotDataset.

The scripted operator drives `triman_sim` in simulated time (see `envs.triman_sim.demonstrations`); the output
has the annotation sidecar, so `lerobot-dats --repo-id REPO --root DIR` retimes it as it is. The parser imports
nothing heavy; the simulator and LeRobot are imported once the arguments are parsed.
"""

import argparse
import json
import sys
import time
from pathlib import Path

from lerobot_triman.encoder_logs import quiet_svt_av1
from lerobot_triman.sim.choices import OBS_TYPES, OPERATORS, STAGINGS, TASKS, VARIATION


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lerobot-triman-sim-demos", description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--num-episodes", type=int, required=True)
    parser.add_argument("--repo-id", required=True)
    parser.add_argument("--root", required=True, help="the new dataset's folder (must not exist)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i (start pose, timing noise)")
    parser.add_argument("--fps", type=int, default=50)
    parser.add_argument(
        "--obs-type",
        default="wrist_view_agent_pos",
        choices=OBS_TYPES,
        help="as --env.obs_type of triman_sim, whose default it is (train and evaluate with the same one): "
        "wrist_view_agent_pos (default) also stores each arm's wrist view (retimed with its arm), "
        "wrist_cameras_agent_pos three wrist cameras, environment_state_agent_pos the world's object state "
        "(lerobot-dats then needs --drop-features for it), agent_pos the joints alone (too little for stock ACT, "
        "which needs an image or an environment state)",
    )
    parser.add_argument(
        "--operator",
        default="kind",
        choices=OPERATORS,
        help="kind: leaders always on the held arms, starts in LR; hands: kind with a person's tremor and encoder "
        "noise; person: starts in the first segment's pair, re-aligns a leader after each switch at hand speed, "
        "tremor, pauses (see OperatorStyle); paper: the paper's operator, slow segments and a pause at each switch",
    )
    parser.add_argument(
        "--staging",
        default="task",
        choices=STAGINGS,
        help="task: the task's script; paper: the paper's finer staging of bag_tape, lid_eraser and tray_hold (the "
        "others have one); evaluate with the same --env.staging",
    )
    parser.add_argument("--start-noise-deg", type=float, default=1.0, help="each joint starts within this of home")
    parser.add_argument("--object-jitter-m", type=float, default=0.0, help="objects moved by up to this in x, y (m)")
    parser.add_argument("--state-noise", type=float, default=0.0, help="noise on observation.state (deg, mm; SD)")
    parser.add_argument("--view-noise-m", type=float, default=0.0, help="noise on the wrist views' offsets (m; SD)")
    parser.add_argument(
        "--summary",
        default=None,
        help="also write a JSON list here: per episode its seed, length and time to success on its own clock (s)",
    )
    args = parser.parse_args(argv)
    from lerobot_triman.envs.triman_sim.demonstrations import record_demonstrations

    quiet_svt_av1()
    started = time.monotonic()
    try:
        _, summary = record_demonstrations(
            args.task,
            args.num_episodes,
            args.repo_id,
            args.root,
            seed=args.seed,
            fps=args.fps,
            obs_type=args.obs_type,
            style=args.operator,
            staging=args.staging,
            env_options={name: getattr(args, name) for name in VARIATION},
        )
    except (ValueError, FileExistsError) as exc:
        print(f"lerobot-triman-sim-demos: {exc}", file=sys.stderr)
        return 2
    if args.summary:
        rows = [
            {
                "episode_index": i,
                "seed": args.seed + i,
                "length": s["length"],
                "success": s["success"],
                "success_s": s["steps_to_success"] / args.fps if s["success"] else None,
            }
            for i, s in enumerate(summary)
        ]
        Path(args.summary).write_text(json.dumps(rows, indent=1))
    seconds = sum(s["length"] for s in summary) / args.fps
    succeeded = sum(s["success"] for s in summary)
    print(
        f"{len(summary)} demonstrations of {args.task} ({seconds:.1f} s of robot time, {succeeded} successful) "
        f"in {time.monotonic() - started:.1f} s: {args.root}"
    )
    return 0 if succeeded == len(summary) else 1


if __name__ == "__main__":
    sys.exit(main())
