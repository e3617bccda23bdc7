"""lerobot-triman-sim-demos: N scripted pairwise demonstrations of a simulated task, as a LeRobotDataset.

The scripted operator drives `triman_sim` in simulated time (see `envs.triman_sim.demonstrations`); the output
has the annotation sidecar, so `lerobot-dats --repo-id REPO --root DIR` retimes it as it is.
"""

import argparse
import sys
import time

from lerobot_triman.envs.triman_sim.demonstrations import record_demonstrations
from lerobot_triman.envs.triman_sim.triman_sim_env import OBS_TYPES
from lerobot_triman.sim.tasks import TASK_WORLDS


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lerobot-triman-sim-demos", description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, choices=sorted(TASK_WORLDS))
    parser.add_argument("--num-episodes", type=int, required=True)
    parser.add_argument("--repo-id", required=True)
    parser.add_argument("--root", required=True, help="the new dataset's folder (must not exist)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed + i (start pose, timing noise)")
    parser.add_argument("--fps", type=int, default=50)
    parser.add_argument(
        "--obs-type",
        default="agent_pos",
        choices=OBS_TYPES,
        help="as --env.obs_type of triman_sim: environment_state_agent_pos also stores the world's object state "
        "(lerobot-dats then needs --drop-features for it), wrist_view_agent_pos each arm's wrist view (retimed)",
    )
    args = parser.parse_args(argv)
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
        )
    except (ValueError, FileExistsError) as exc:
        print(f"lerobot-triman-sim-demos: {exc}", file=sys.stderr)
        return 2
    seconds = sum(s["length"] for s in summary) / args.fps
    succeeded = sum(s["success"] for s in summary)
    print(
        f"{len(summary)} demonstrations of {args.task} ({seconds:.1f} s of robot time, {succeeded} successful) "
        f"in {time.monotonic() - started:.1f} s: {args.root}"
    )
    return 0 if succeeded == len(summary) else 1


if __name__ == "__main__":
    sys.exit(main())
