"""lerobot-dats-review: a local web editor for the DATS annotations of a dataset, proposed or reviewed.

    lerobot-dats-review --repo-id me/raw [--root DIR]              # opens the browser on the first episode
    lerobot-dats-review --repo-id me/raw --no-browser --port 8765  # then open the printed address yourself

Per episode: one lane per arm with its segments, predecessor arrows, the three wrist videos in sync with the
commands, lerobot-dats' validation and the Raw / Gap / DATS preview as you edit. Save marks the episode reviewed.
The server listens on 127.0.0.1 only (unless --host) and every request needs the token in the printed address.
Viewing never writes; the dataset's data and videos are never written.

Exit codes: 0 stopped (Ctrl-C), 2 bad input.
"""

import argparse
import secrets
import socket
import sys
import threading
import webbrowser
from pathlib import Path

from lerobot_triman.processors.annotate.sidecar_file import SidecarFileError, read_lines
from lerobot_triman.scripts.lerobot_dats import EXIT_BAD_INPUT, UsageError, doc_parser, load_arm_map


def build_parser() -> argparse.ArgumentParser:
    p = doc_parser("lerobot-dats-review", __doc__)
    p.add_argument("--repo-id", required=True, help="the LeRobotDataset to review")
    p.add_argument("--root", type=Path, help="local dataset root (default: resolve the repo id like LeRobot)")
    p.add_argument("--annotations", type=Path, help="sidecar JSONL (default: <root>/meta/dats/annotations.jsonl)")
    p.add_argument("--arm-map", help="JSON file, or ARM=PREFIX,... (default: L=left_,R=right_,O=aux_)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1, this machine)")
    p.add_argument("--port", type=int, default=0, help="port (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="only print the address")
    return p


def serve(app, sock: socket.socket, url: str, open_browser: bool) -> None:
    """Run uvicorn on `sock`; once it accepts connections print `url` (one flushed line) and open the browser."""
    import uvicorn

    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off"))

    def announce() -> None:
        while not server.started:
            if server.should_exit:
                return
            threading.Event().wait(0.02)
        print(url, flush=True)
        if open_browser:
            webbrowser.open(url)

    threading.Thread(target=announce, daemon=True).start()
    server.run(sockets=[sock])


def run(args: argparse.Namespace) -> int:
    from lerobot_triman.processors.dats.source import default_sidecar, open_source
    from lerobot_triman.review.server import create_app
    from lerobot_triman.review.session import ReviewSession

    arm_map = load_arm_map(args.arm_map)
    source = open_source(args.repo_id, args.root)
    sidecar = args.annotations or default_sidecar(source)
    read_lines(sidecar)  # refuse a sidecar the editor could not save into, before serving
    session = ReviewSession(source, sidecar, arm_map)
    try:
        sock = socket.create_server((args.host, args.port))
    except OSError as exc:
        raise UsageError(f"cannot listen on {args.host}:{args.port}: {exc.strerror}. Fix: another --port") from None
    # Accepted connections inherit this. asyncio sets it itself only on sockets made with proto=IPPROTO_TCP, which
    # create_server's are not: without it every keep-alive response waits ~40 ms for a delayed ACK.
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    token = secrets.token_urlsafe(24)
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    serve(create_app(session, token), sock, f"http://{shown}:{port}/?token={token}", not args.no_browser)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # Imported once the arguments are parsed: `--help` and argument errors do not wait for torch and LeRobot.
    from lerobot_triman.processors.annotate.recordings import RecordingError
    from lerobot_triman.processors.dats.source import SourceError

    try:
        return run(args)
    except (UsageError, SourceError, RecordingError, SidecarFileError) as exc:
        print(f"lerobot-dats-review: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
