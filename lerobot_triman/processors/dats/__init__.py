"""DATS: Dependency-Aware Tri-Arm Scheduling (TriManPolicy paper, Sec. III-C to III-E and IV-C).

The core reads like the paper and does no I/O: `ticks` (the 0.01 s clock), `graph` (G_n), `annotations` (the
sidecar format and its validation), `schedule` (CP-SAT), `timeline` (Raw, Gap and DATS placements, time maps),
`audit` (eligible pairs, co-window coverage, summaries), `arm_map` (which features belong to which arm) and
`report` (JSON and Markdown rendering). `source` reads datasets and sidecars from disk or the Hub.
"""
