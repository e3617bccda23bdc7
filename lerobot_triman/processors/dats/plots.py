"""Figures for the audit: a Gantt chart per episode and the dataset's duration-vs-coverage scatter (paper, Fig. 6)."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

from .audit import EpisodeAudit, best_window
from .ticks import TICK_S

TITLES = {"raw": "Raw (as recorded)", "gap": "Gap (idle removed)", "dats": "DATS (retimed)"}


def gantt(audit: EpisodeAudit, timeline: str, horizon: int, fps: int, path: Path) -> None:
    """Raw above, the output timeline below: one lane per arm or resource, segments labelled, dependency arrows,
    and the horizon-H window holding the most eligible pairs on the output timeline marked on both."""
    lanes = list(dict.fromkeys(r for seg in audit.graph.raw_order for r in seg.occupies))
    colours = plt.get_cmap("tab20")
    colour = {seg.id: colours(i % 20) for i, seg in enumerate(audit.graph.raw_order)}
    end_s = max(max(tl.ends.values()) for tl in audit.timelines.values()) * TICK_S
    end_s = max(end_s, audit.durations_s["raw"])
    first, covered = best_window(audit.timelines[timeline], audit.eligible_pairs, fps, horizon)
    fig, axes = plt.subplots(2, 1, figsize=(11, 1.3 + 1.1 * len(lanes)), sharex=True, squeeze=True)
    for ax, name in zip(axes, ("raw", timeline), strict=True):
        tl = audit.timelines[name]
        ax.axvspan(first / fps, (first + horizon) / fps, color="purple", alpha=0.12, lw=0)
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
        ax.set_title(
            f"{TITLES[name]}: {duration:.2f} s" + ("" if cov is None else f", co-window coverage {100 * cov:.0f}%"),
            fontsize=9,
            loc="left",
        )
        ax.set_yticks(range(len(lanes)), lanes)
        ax.set_ylim(len(lanes) - 0.5, -0.5)
        ax.grid(axis="x", alpha=0.3)
    axes[-1].set_xlim(0, end_s * 1.02)
    axes[-1].set_xlabel(f"time (s); shaded: a {horizon}-sample window holding {covered} eligible pair(s) on {timeline}")
    fig.suptitle(f"Episode {audit.episode_index} — {audit.task}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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


def save_plots(folder: Path, audits: list[EpisodeAudit], report: dict, timeline: str) -> None:
    """`episode_XXXXXX.png` per output episode (numbered like the output dataset) and `duration_vs_coverage.png`."""
    folder.mkdir(parents=True, exist_ok=True)
    for out_index, audit in enumerate(audits):
        gantt(audit, timeline, report["horizon"], report["fps"], folder / f"episode_{out_index:06d}.png")
    duration_coverage_scatter(audits, folder / "duration_vs_coverage.png")
