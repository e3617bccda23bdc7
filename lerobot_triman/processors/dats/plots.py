"""Figures for the audit: a Gantt chart per episode and the dataset's duration-vs-coverage scatter (paper, Fig. 6)."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

from .audit import EpisodeAudit, best_window
from .ticks import TICK_S

TITLES = {"raw": "Raw (as recorded)", "gap": "Gap (idle removed)", "dats": "DATS (retimed)"}
SELECTED_FIRST = 5  # `selected`: the first episodes,
SELECTED_CHANGED = 5  # and those the retiming shortens most
WINDOW = "purple"  # the shaded co-window


def gantt(audit: EpisodeAudit, timeline: str, horizon: int, fps: int, path: Path) -> None:
    """`gantt_figure`, saved to `path` (PNG)."""
    fig = gantt_figure(audit, timeline, horizon, fps)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def gantt_figure(audit: EpisodeAudit, timeline: str, horizon: int, fps: int) -> plt.Figure:
    """Raw above, the output timeline below: one lane per arm or resource, segments labelled, dependency arrows,
    and on each panel the horizon-H window holding the most eligible pairs on that timeline, shaded (none where no
    window holds a pair)."""
    lanes = list(dict.fromkeys(r for seg in audit.graph.raw_order for r in seg.occupies))
    colours = plt.get_cmap("tab20")
    colour = {seg.id: colours(i % 20) for i, seg in enumerate(audit.graph.raw_order)}
    end_s = max(max(tl.ends.values()) for tl in audit.timelines.values()) * TICK_S
    end_s = max(end_s, audit.durations_s["raw"])
    height = 1.3 + 1.1 * len(lanes)  # inches
    fig, axes = plt.subplots(2, 1, figsize=(11, height), sharex=True, squeeze=True)
    # Fixed margins (inches) rather than tight_layout, which draws the figure once more to measure it.
    fig.subplots_adjust(left=0.6 / 11, right=1 - 0.15 / 11, top=1 - 0.45 / height, bottom=0.5 / height, hspace=0.45)
    for ax, name in zip(axes, ("raw", timeline), strict=True):
        tl = audit.timelines[name]
        first, covered = best_window(tl, audit.eligible_pairs, fps, horizon)
        if covered:
            ax.axvspan(first / fps, (first + horizon) / fps, color=WINDOW, alpha=0.12, lw=0)
        for seg in audit.graph.segments:
            start, stop = tl.starts[seg.id] * TICK_S, tl.ends[seg.id] * TICK_S
            for lane in seg.occupies:
                y = lanes.index(lane)
                ax.add_patch(Rectangle((start, y - 0.38), stop - start, 0.76, fc=colour[seg.id], ec="black", lw=0.6))
                ax.text((start + stop) / 2, y, seg.id, ha="center", va="center", fontsize=7, clip_on=True)
            for pred in seg.after:
                p = audit.graph.by_id[pred]
                ax.annotate(
                    "",
                    xy=(start, lanes.index(seg.occupies[0])),
                    xytext=(tl.ends[pred] * TICK_S, lanes.index(p.occupies[0])),
                    arrowprops={"arrowstyle": "->", "color": "dimgray", "lw": 0.8, "shrinkA": 0, "shrinkB": 0},
                )
        duration = audit.durations_s[name]
        cov = audit.coverage[name]
        held = f"; shaded: a window holding {covered} of them" if covered else ""
        ax.set_title(
            f"{TITLES[name]}: {duration:.2f} s"
            + ("" if cov is None else f", co-window coverage {100 * cov:.0f}% of eligible pairs{held}"),
            fontsize=9,
            loc="left",
        )
        ax.set_yticks(range(len(lanes)), lanes)
        ax.set_ylim(len(lanes) - 0.5, -0.5)
        ax.grid(axis="x", alpha=0.3)
    axes[-1].set_xlim(0, end_s * 1.02)
    axes[-1].set_xlabel(f"time (s); shaded: the {horizon}-sample window holding the most eligible pairs")
    fig.suptitle(f"Episode {audit.episode_index} — {audit.task}", fontsize=10)
    return fig


def duration_coverage_scatter(audits: list[EpisodeAudit], path: Path) -> None:
    """Per episode, Gap−DATS duration (s) against the DATS−Gap coverage gain (pp); outlined: task means."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    tasks = list(dict.fromkeys(a.task for a in audits))
    colours = plt.get_cmap("tab10")
    for i, task in enumerate(tasks):
        points = [
            (a.durations_s["gap"] - a.durations_s["dats"], 100 * (a.coverage["dats"] - a.coverage["gap"]))
            for a in audits
            if a.task == task and a.coverage["dats"] is not None
        ]
        if not points:
            continue
        xs, ys = zip(*points, strict=True)
        ax.scatter(xs, ys, color=colours(i % 10), alpha=0.45, s=22, label=task)
        ax.scatter([sum(xs) / len(xs)], [sum(ys) / len(ys)], color=colours(i % 10), s=110, edgecolors="black", lw=1.5)
    ax.axhline(0, color="gray", lw=0.8)
    ax.axvline(0, color="gray", lw=0.8)
    ax.set_xlabel("Gap − DATS duration (s)  →  shorter DATS timeline")
    ax.set_ylabel("DATS − Gap co-window coverage (pp)")
    ax.set_title("Duration change vs co-window gain per episode (outlined: task means)", fontsize=9)
    if tasks:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def gantt_episodes(audits: list[EpisodeAudit], timeline: str, which: str) -> list[int]:
    """The output episodes (0-based, in output order) that get a Gantt chart: `all`, `none`, or `selected`: the
    first SELECTED_FIRST and the SELECTED_CHANGED whose `timeline` shortens them most (1 - timeline / Raw)."""
    if which == "none":
        return []
    if which == "all":
        return list(range(len(audits)))
    shortened = sorted(
        range(len(audits)), key=lambda i: (-(1 - audits[i].durations_s[timeline] / audits[i].durations_s["raw"]), i)
    )
    return sorted({*range(min(SELECTED_FIRST, len(audits))), *shortened[:SELECTED_CHANGED]})


def draw_gantts(
    indices: range, folder: Path, *, audits: dict[int, EpisodeAudit], timeline: str, horizon: int, fps: int
) -> None:
    """`episode_XXXXXX.png` (numbered like the output dataset) for the output episodes in `indices` that `audits`
    holds; a shard task draws its own."""
    for out_index in indices:
        if out_index in audits:
            folder.mkdir(parents=True, exist_ok=True)
            gantt(audits[out_index], timeline, horizon, fps, folder / f"episode_{out_index:06d}.png")
