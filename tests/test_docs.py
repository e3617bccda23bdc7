"""The documentation: the MkDocs site builds strictly, and every command it quotes uses flags that exist.

- `mkdocs build --strict` fails on a broken link or anchor and on a page missing from `nav` (mkdocs.yml).
- Every shell command in a ```bash / ```sh / ```console block of README.md and docs/*.md is extracted
  (backslash continuations joined, comments, environment prefixes and `sudo` dropped, `&&`, `||`, `;` and
  pipes split). For this project's argparse commands ([project.scripts] in pyproject.toml), each `--flag` must
  appear in that command's `--help` (or `<command> <subcommand> --help`). Commands that parse their flags with
  draccus (stock LeRobot's and the two of ours that run LeRobot's own entry points) are parsed, without running
  anything, against their config class in one process, after `register_third_party_plugins()`, as LeRobot's
  `parser.wrap()` does: an unknown field or an invalid `.type` choice fails.
"""

import functools
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DOC_FILES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
OWN_COMMANDS = set(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"])
# Commands whose flags are draccus fields: (module, the function `parser.wrap()` / `draccus.wrap()` decorates).
DRACCUS_COMMANDS = {
    "lerobot-record": ("lerobot.scripts.lerobot_record", "record"),
    "lerobot-triman-record": ("lerobot.scripts.lerobot_record", "record"),
    "lerobot-teleoperate": ("lerobot.scripts.lerobot_teleoperate", "teleoperate"),
    "lerobot-replay": ("lerobot.scripts.lerobot_replay", "replay"),
    "lerobot-calibrate": ("lerobot.scripts.lerobot_calibrate", "calibrate"),
    "lerobot-train": ("lerobot.scripts.lerobot_train", "train"),
    "lerobot-eval": ("lerobot.scripts.lerobot_eval", "eval_main"),
    "lerobot-rollout": ("lerobot.scripts.lerobot_rollout", "rollout"),
    "lerobot.async_inference.robot_client": ("lerobot.async_inference.robot_client", "async_client"),
    "lerobot.async_inference.policy_server": ("lerobot.async_inference.policy_server", "serve"),
    "lerobot-triman-policy-server": ("lerobot.async_inference.policy_server", "serve"),
}
FENCE = re.compile(r"^(?P<indent>[ \t]*)```(?:bash|sh|console)[^\n]*\n(?P<body>.*?)^(?P=indent)```", re.M | re.S)
OPERATORS = {"&&", "||", ";", "|", "&", "(", ")"}
WRAPPERS = {"sudo", "{", "}", "!", "time", "exec", "then", "do"}
ENV_PREFIX = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
COMMAND_V = re.compile(r"^\$\(command -v ([\w.-]+)\)$")


class Command:
    def __init__(self, file: Path, line: int, argv: list[str]):
        self.file, self.line, self.argv = file, line, argv

    @property
    def where(self) -> str:
        return f"{self.file.relative_to(REPO)}:{self.line}"

    def __repr__(self) -> str:
        return f"{self.where}: {shlex.join(self.argv)}"


def split_command_line(text: str) -> list[list[str]]:
    """One shell line -> its simple commands (program first), operators split, prefixes dropped."""
    lexer = shlex.shlex(text, posix=True, punctuation_chars=";&|()")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    commands, current = [], []
    for token in lexer:
        if token in OPERATORS or set(token) <= set(";&|()"):
            commands.append(current)
            current = []
        else:
            current.append(token)
    commands.append(current)
    out = []
    for argv in commands:
        while argv and (argv[0] in WRAPPERS or ENV_PREFIX.match(argv[0])):
            argv = argv[1:]
        if not argv:
            continue
        program = COMMAND_V.sub(r"\1", argv[0])
        if program.endswith(("/python", "/python3")) or program in ("python", "python3", "python3.12"):
            if len(argv) > 2 and argv[1] == "-m":
                out.append([argv[2], *argv[3:]])
            continue  # `python -c ...`, `python script.py`: not a console script
        out.append([Path(program).name, *argv[1:]])
    return out


def quoted_commands(files: list[Path] = DOC_FILES) -> list[Command]:
    found = []
    for file in files:
        text = file.read_text()
        for block in FENCE.finditer(text):
            first = text.count("\n", 0, block.start("body")) + 1
            lines = [line[len(block["indent"]) :] for line in block["body"].splitlines()]
            logical, start = "", None
            for number, line in enumerate(lines, first):
                line = re.sub(r"^\$ ", "", line) if not logical else line
                start = number if start is None else start
                if line.rstrip().endswith("\\"):
                    logical += line.rstrip()[:-1] + " "
                    continue
                logical += line
                found.extend(Command(file, start, argv) for argv in split_command_line(logical))
                logical, start = "", None
    return found


COMMANDS = quoted_commands()


def flags(argv: list[str]) -> list[str]:
    return [arg.split("=", 1)[0] for arg in argv[1:] if arg.startswith("--")]


# One fresh interpreter answers every question, so LeRobot is imported once, not once per `--help` (seconds each):
# - `helps`: each program's `--help` (and `<program> <subcommand> --help` where the program's usage lists
#   subcommands), run through its console-script entry point exactly as the installed command runs it;
# - `parses`: each draccus command's arguments parsed as LeRobot's `parser.wrap()` parses them, running nothing.
PROBE = r"""
import contextlib, importlib, importlib.metadata, inspect, io, json, logging, re, sys, warnings
warnings.simplefilter("ignore")
request = json.load(sys.stdin)
scripts = {e.name: e for e in importlib.metadata.entry_points(group="console_scripts")}

def run_help(argv):
    out, err = io.StringIO(), io.StringIO()
    sys.argv = argv
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            scripts[argv[0]].load()()
    except SystemExit as e:
        code = e.code or 0
    if code:
        return {"error": f"{' '.join(argv)} exited {code}: {err.getvalue()[-2000:]}"}
    return {"text": out.getvalue()}

helps = {}
for program, positional in request["helps"]:
    top = helps.setdefault(program, run_help([program, "--help"]))
    choice = re.search(r"^positional arguments:\n\s+\{([\w,-]+)\}", top.get("text", ""), re.M)  # subparsers
    if positional and choice and positional in choice[1].split(","):
        helps.setdefault(f"{program} {positional}", run_help([program, positional, "--help"]))

logging.disable(logging.CRITICAL)
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
import draccus
from lerobot.configs import parser as lerobot_parser
parses = []
for program, module, function, args in request["parses"]:
    sys.argv = [program]  # argparse names the program in its messages
    fn = inspect.unwrap(getattr(importlib.import_module(module), function))
    cls = next(iter(inspect.signature(fn).parameters.values())).annotation
    if hasattr(cls, "__get_path_fields__"):  # `--policy.path=...` is read later by the command itself
        args = lerobot_parser.filter_path_args(cls.__get_path_fields__(), args)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            draccus.parse(config_class=cls, args=args)
        parses.append(None)
    except SystemExit:  # argparse's stage: an unknown flag, an invalid `.type` choice, a value of the wrong type
        parses.append(" ".join(line for line in err.getvalue().splitlines() if "error:" in line) or err.getvalue())
    except draccus.utils.DecodingError as e:  # a known field with a value it cannot take
        # A quoted command may elide required fields (`...`); that is not a flag error.
        parses.append(None if e.message.startswith("Missing required field") else f"{type(e).__name__}: {e}")
    except draccus.utils.ParsingError:
        # Every flag was recognised; the config's own __post_init__ refused the incomplete set (a quoted command's
        # `--policy.path` is removed here, as `parser.wrap()` removes it before LeRobot loads the checkpoint).
        parses.append(None)
print("RESULTS " + json.dumps({"helps": helps, "parses": parses}))
"""


def first_positional(argv: list[str]) -> str | None:
    """A subcommand, if any, comes right after the program (`lerobot-triman-can setup --persist`)."""
    return argv[1] if len(argv) > 1 and not argv[1].startswith("-") else None


def draccus_args(argv: list[str]) -> list[str]:
    """The `--key=value` arguments; a bare `...` elides the rest, and a `...` value stands for any text."""
    args = []
    for arg in argv[1:]:
        if arg.startswith("--"):
            key, _, value = arg.partition("=")
            args.append(f"{key}=placeholder" if value and not value.strip(".") else arg)
    return args


ARGPARSE_QUOTED = [c for c in COMMANDS if c.argv[0] in OWN_COMMANDS and c.argv[0] not in DRACCUS_COMMANDS]
DRACCUS_QUOTED = [c for c in COMMANDS if c.argv[0] in DRACCUS_COMMANDS]


@functools.cache
def probe() -> dict:
    request = {
        "helps": sorted({(c.argv[0], first_positional(c.argv)) for c in ARGPARSE_QUOTED}, key=str),
        "parses": [[c.argv[0], *DRACCUS_COMMANDS[c.argv[0]], draccus_args(c.argv)] for c in DRACCUS_QUOTED],
    }
    result = subprocess.run(
        [sys.executable, "-c", PROBE],
        input=json.dumps(request),
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    marker = [line for line in result.stdout.splitlines() if line.startswith("RESULTS ")]
    assert result.returncode == 0 and marker, f"the command probe did not run:\n{result.stderr[-3000:]}"
    return json.loads(marker[-1].removeprefix("RESULTS "))


def test_the_docs_quote_the_commands_they_should():
    programs = {command.argv[0] for command in COMMANDS}
    assert {"lerobot-dats", "lerobot-triman-record", "lerobot-triman-can", "lerobot-train"} <= programs, programs
    assert any(c.argv[:2] == ["lerobot-dats", "--demo"] and c.file.name == "README.md" for c in COMMANDS)
    assert any(c.argv == ["pytest"] and c.file.name == "README.md" for c in COMMANDS)  # env prefix and `&&`


def test_command_extraction_handles_the_shell_forms_the_docs_use(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "```bash\nHF_HUB_OFFLINE=1 .venv/bin/lerobot-dats --repo-id x \\\n  --dry-run   # a comment --not-a-flag\n"
        'sudo "$(command -v lerobot-triman-can)" setup --persist && a --b | c; python -m m.n --k=1\n```\n'
        "  ```console\n  $ lerobot-dats-review --no-browser\n  ```\n"
    )
    argvs = [c.argv for c in quoted_commands([page])]
    assert argvs == [
        ["lerobot-dats", "--repo-id", "x", "--dry-run"],
        ["lerobot-triman-can", "setup", "--persist"],
        ["a", "--b"],
        ["c"],
        ["m.n", "--k=1"],
        ["lerobot-dats-review", "--no-browser"],
    ]


def test_mkdocs_site_builds_strictly(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    # A warning, and the lines that continue it (the pages missing from nav are listed below their warning).
    problems = [line for line in result.stderr.splitlines() if line.startswith(("WARNING", "ERROR", "Error", "  - "))]
    assert result.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(problems or [result.stderr[-3000:]])


def test_our_commands_use_only_flags_their_help_lists():
    assert ARGPARSE_QUOTED
    helps = probe()["helps"]
    unknown = []
    for command in ARGPARSE_QUOTED:
        program, positional = command.argv[0], first_positional(command.argv)
        key = f"{program} {positional}" if f"{program} {positional}" in helps else program
        assert "text" in helps[key], helps[key]["error"]
        for flag in flags(command.argv):
            if not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", helps[key]["text"]):
                unknown.append(f"{command.where}: `{key} --help` lists no {flag} (in {command!r})")
    assert not unknown, "unknown flags in the docs:\n" + "\n".join(unknown)


def test_draccus_commands_parse_with_their_config_classes():
    assert DRACCUS_QUOTED
    errors = probe()["parses"]
    bad = [
        f"{c.where}: `{c.argv[0]}`: {e.strip()} (in {c!r})" for c, e in zip(DRACCUS_QUOTED, errors, strict=True) if e
    ]
    assert not bad, "commands in the docs that their parser refuses:\n" + "\n".join(bad)


IMAGE = re.compile(r"!\[[^\]]*\]\((?P<path>[^)\s]+)\)")
FIGURES = REPO / "docs" / "figures"


def test_every_figure_names_the_script_and_the_stored_source_it_comes_from():
    """Each image a page shows is in docs/figures/ with its provenance in figures.json (a script that exists, the
    stored results it was drawn from, which exist), and the caption under it names that script; every stored
    figure is shown somewhere."""
    index = json.loads((FIGURES / "figures.json").read_text())
    shown = set()
    for page in DOC_FILES:
        text = page.read_text()
        for image in IMAGE.finditer(text):
            path = (page.parent / image["path"]).resolve()
            assert path.parent == FIGURES and path.is_file(), f"{page.name}: {image['path']} is not in docs/figures/"
            entry, caption = index[path.name], text[image.end() : image.end() + 800]
            assert (REPO / entry["script"]).is_file() and entry["script"] in caption, (page.name, path.name)
            if isinstance(entry["source"], str):  # stored results, rather than commands run afresh
                assert all((REPO / entry["source"] / name).is_file() for name in entry["files"]), path.name
            shown.add(path.name)
    assert shown == set(index)


def test_the_paper_regime_quoted_is_the_stored_one():
    """docs/closed-loop.md quotes the regime table exactly as `paper_suite.py --table` prints it from the stored
    paper_suite_regime.json, which holds the paper's six tasks with the paper's numbers of demonstrations."""
    from benchmarks import paper_suite

    stored = json.loads((REPO / "benchmarks/results/paper_suite_regime.json").read_text())
    assert paper_suite.regime_table(stored) in (REPO / "docs/closed-loop.md").read_text()
    assert [row["task"] for row in stored["tasks"]] == list(paper_suite.PAPER)
    assert [row["episodes"] for row in stored["tasks"]] == [row["n"] for row in paper_suite.PAPER.values()]


def pilot_sections(text: str) -> dict[int, str]:
    """docs/closed-loop.md's pilot sections by number: from '**Pilot N**' to the next pilot or heading."""
    parts = re.split(r"^(?=\*\*Pilot \d+\*\*|## )", text, flags=re.M)
    return {int(re.match(r"\*\*Pilot (\d+)", p).group(1)): p for p in parts if p.startswith("**Pilot")}


def table_rows(section: str) -> list[list[str]]:
    lines = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| task ")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines]


# The columns a short pilot table keeps of `closed_loop_stats.markdown_table`'s (task, policy, execution, success,
# Wilson interval, time over successes, mean time with failures at cap).
SHORT_COLUMNS = (0, 1, 2, 3, 4, 7, 9)


def test_every_pilot_table_is_its_stored_results():
    """Each pilot's table in docs/closed-loop.md is `closed_loop_stats`' table of its stored folder, whole or in the
    short form, row for row: no figure without its results file, none left out."""
    from benchmarks import closed_loop_stats as stats

    sections = pilot_sections((REPO / "docs/closed-loop.md").read_text())
    assert sorted(sections) == [1, 2, 3, 4]
    for number, section in sections.items():
        folder = REPO / "benchmarks/results" / ("paper_suite_pilot" + ("" if number == 1 else f"_{number}"))
        trials = [trial for result in stats.load_results(folder) for trial in result["trials"]]
        stored = table_rows(stats.markdown_table(stats.summarise(trials)))
        quoted = table_rows(section)
        short = [[row[i] for i in SHORT_COLUMNS] for row in stored]
        assert quoted in (stored, short), f"pilot {number}'s table is not {folder.name}'s"
