"""The audit as data (report.json) and as text (Markdown tables laid out like the paper's Tables III and IV)."""

from dataclasses import asdict

from .annotations import Problem
from .audit import TIMELINES, EpisodeAudit, MeanSD, TaskSummary, summarise
from .ticks import TICK_S


def _r(value: float | None, digits: int = 6) -> float | None:
    return None if value is None else round(value, digits)


def _mean_sd(stat: MeanSD) -> dict:
    return {"mean": _r(stat.mean), "sd": _r(stat.sd), "n": stat.n}


def episode_record(audit: EpisodeAudit) -> dict:
    sched = audit.schedule
    return {
        "episode_index": audit.episode_index,
        "task": audit.task,
        "status": sched.status,
        "makespan_ticks": sched.makespan,
        "bound_ticks": sched.bound,
        "canonical": sched.canonical,
        "solve_time_s": _r(sched.solve_time_s),
        "durations_s": {k: _r(v) for k, v in audit.durations_s.items()},
        "eligible_pairs": len(audit.eligible_pairs),
        "eligible_pair_ids": [list(p) for p in audit.eligible_pairs],
        "coverage": {k: _r(v) for k, v in audit.coverage.items()},
        "segments": [
            {
                "id": s.id,
                "arms": list(s.arms),
                "raw_start_tick": s.raw_start_tick,
                "raw_end_tick": s.raw_end_tick,
                "gap_start_tick": s.gap_start_tick,
                "start_tick": s.start_tick,
                "end_tick": s.end_tick,
                "earlier_than_raw_s": _r(s.earlier_than_raw_s),
                "earlier_than_gap_s": _r(s.earlier_than_gap_s),
            }
            for s in audit.segments
        ],
    }


def task_record(summary: TaskSummary) -> dict:
    return {
        "task": summary.task,
        "episodes": summary.episodes,
        "eligible_pairs": summary.eligible_pairs,
        "durations_s": {k: _mean_sd(v) for k, v in summary.durations_s.items()},
        "coverage": {k: _mean_sd(v) for k, v in summary.coverage.items()},
    }


def build_report(
    audits: list[EpisodeAudit], *, fps: int, horizon: int, warnings: list[Problem], extra: dict | None = None
) -> dict:
    """The JSON report: settings, one record per episode, per-task summaries and the macro-mean."""
    tasks, macro = summarise(audits)
    return {
        "fps": fps,
        "tick_s": TICK_S,
        "horizon": horizon,
        **(extra or {}),
        "episodes": [episode_record(a) for a in audits],
        "summary": {
            "tasks": [task_record(t) for t in tasks],
            "macro_mean_coverage": {k: _r(v) for k, v in macro.items()},
            "episodes": len(audits),
            "eligible_pairs": sum(len(a.eligible_pairs) for a in audits),
        },
        "warnings": [{**asdict(p), "text": str(p)} for p in warnings],
    }


def _fmt(stat: dict, scale: float = 1.0, digits: int = 1) -> str:
    if stat["mean"] is None:
        return "–"
    mean = f"{stat['mean'] * scale:.{digits}f}"
    return mean if stat["sd"] is None else f"{mean} ± {stat['sd'] * scale:.{digits}f}"


def _status(episode: dict, tick_s: float) -> str:
    """The solve status with what it leaves unproven: the bound of an unproven makespan, a cut tie-break."""
    if episode["status"] != "OPTIMAL":
        return f"{episode['status']} (≥ {episode['bound_ticks'] * tick_s:.2f} s)"
    return "OPTIMAL" if episode["canonical"] else "OPTIMAL, not canonical"


def render_markdown(report: dict) -> str:
    """Per-episode results, then duration and coverage tables per task with the unweighted macro-mean."""
    lines = [
        "## DATS audit",
        "",
        f"{report['summary']['episodes']} episodes at {report['fps']} fps; co-window horizon "
        f"H = {report['horizon']} samples ({report['horizon'] / report['fps']:.2f} s).",
        "",
        "| Episode | Task | Status | Raw (s) | Gap (s) | DATS (s) | Pairs | Cov. Raw | Cov. Gap | Cov. DATS |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for ep in report["episodes"]:
        d, c = ep["durations_s"], ep["coverage"]
        cov = ["–" if c[k] is None else f"{100 * c[k]:.1f}%" for k in TIMELINES]
        lines.append(
            f"| {ep['episode_index']} | {ep['task']} | {_status(ep, report['tick_s'])} | {d['raw']:.2f} | "
            f"{d['gap']:.2f} | {d['dats']:.2f} | {ep['eligible_pairs']} | {' | '.join(cov)} |"
        )
    tasks = report["summary"]["tasks"]
    lines += [
        "",
        "### Supervision duration (s, mean ± sample SD)",
        "",
        "| Task | N | Raw | Gap | DATS | Gap−DATS |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for t in tasks:
        d = t["durations_s"]
        lines.append(
            f"| {t['task']} | {t['episodes']} | {_fmt(d['raw'])} | {_fmt(d['gap'])} | {_fmt(d['dats'])} | "
            f"{_fmt(d['gap_minus_dats'])} |"
        )
    lines += [
        "",
        "### Eligible-pair co-window coverage ρ (%, episode mean ± sample SD)",
        "",
        "| Task | N | Pairs | Raw | Gap | DATS |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for t in tasks:
        c = t["coverage"]
        lines.append(
            f"| {t['task']} | {t['episodes']} | {t['eligible_pairs']} | "
            + " | ".join(_fmt(c[k], 100) for k in TIMELINES)
            + " |"
        )
    macro = report["summary"]["macro_mean_coverage"]
    lines.append(
        f"| All / macro-mean | {report['summary']['episodes']} | {report['summary']['eligible_pairs']} | "
        + " | ".join(_fmt({"mean": macro[k], "sd": None}, 100) for k in TIMELINES)
        + " |"
    )
    if report.get("video"):
        lines += [
            "",
            "### Video frames per camera (copied packets decode bit-identically to their source frames)",
            "",
            "| Camera | Mode | Copied | Repeated keyframes | Re-encoded | Why |",
            "|---|---|---:|---:|---:|---|",
        ]
        for key, v in report["video"].items():
            counts = " | ".join(str(v.get(c, "–")) for c in ("copied", "repeated", "reencoded"))
            lines.append(f"| {key} | {v['mode']} | {counts} | {v['reason']} |")
    if report.get("language"):
        lines += ["", language_line(report["language"])]
    if report.get("plots"):
        lines += ["", plots_line(report["plots"])]
    if report["warnings"]:
        lines += ["", "### Warnings", ""] + [f"- {w['text']}" for w in report["warnings"]]
    return "\n".join(lines) + "\n"


def plots_line(plots: dict) -> str:
    """Which figures `plots/` holds (`--plots`)."""
    if plots["gantt"] == "none":
        return "Plots: none drawn (`--plots none`)."
    drawn = ", ".join(str(i) for i in plots["episodes"])
    which = "every episode" if plots["gantt"] == "all" else "the first ones and those the retiming shortens most"
    return (
        f"Plots: Gantt charts of output episodes {drawn} ({which}; `--plots all` draws every one) and the "
        "duration-vs-coverage scatter."
    )


def language_line(language: dict) -> str:
    """What became of LeRobot's language rows (`language.RetimedLanguage.counts`, summed)."""

    def styles(counts: dict) -> str:
        return ", ".join(f"{n} {style}" for style, n in sorted(counts.items())) or "none"

    return (
        f"Language columns: {language['subtask_rows']} `subtask` rows built from the annotations (replacing "
        f"{language['replaced_subtask_rows']} of the source's); kept {styles(language['kept'])}; moved with their "
        f"arm {styles(language['moved'])}; dropped, no arm's moment {styles(language['dropped'])}."
    )
