"""Plots of one trial over simulated time for the audit: tool-tip heights, jaw openings and object
heights, with the trial's events marked (inline SVG, deterministic bytes, via reports/plots.py)."""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from sufia.records import ArmState, Event, ObjectPoses
from sufia.reports.plots import _svg, plt

EVENT_COLOURS = {"grasp": "#2e7d32", "release": "#6d4c41", "verify_ok": "#1565c0", "verify_mismatch": "#c62828",
                 "replan": "#ef6c00", "transfer_control": "#c62828", "error": "#c62828", "perturbation": "#8e24aa"}


def _series(records: list[Any]) -> tuple[dict, dict, dict]:
    tips, jaws, objects = defaultdict(list), defaultdict(list), defaultdict(list)
    for record in records:
        if isinstance(record, ArmState):
            tips[record.arm].append((record.sim_time_s, 1000 * float(record.tip_position[2])))
            jaws[record.arm].append((record.sim_time_s, float(record.jaw_angle)))
        elif isinstance(record, ObjectPoses):
            for name, (position, _quat) in record.poses.items():
                if not name.endswith("_tip"):
                    objects[name].append((record.sim_time_s, 1000 * float(position[2])))
    return tips, jaws, objects


def trial_plots(records: list[Any]) -> str | None:
    """One figure of three panels sharing the sim-time axis; None when the trial has no robot state."""
    tips, jaws, objects = _series(records)
    if not tips:
        return None
    events = [r for r in records if isinstance(r, Event)]
    figure, axes = plt.subplots(3, 1, figsize=(9, 6.4), sharex=True)
    panels = ((axes[0], tips, "tool-tip height (mm)"), (axes[1], jaws, "jaw opening (rad)"),
              (axes[2], objects, "object height (mm)"))
    for axis, series, label in panels:
        for name, points in sorted(series.items()):
            axis.plot([t for t, _ in points], [v for _, v in points], label=name, linewidth=1.4)
        axis.set_ylabel(label, fontsize=9)
        axis.grid(True, linewidth=0.3, alpha=0.6)
        if series:
            axis.legend(fontsize=7, loc="upper left", ncol=4)
        for event in events:
            axis.axvline(event.sim_time_s, color=EVENT_COLOURS.get(event.event, "#9e9e9e"), linewidth=0.9,
                         linestyle="--", alpha=0.8)
    for event in events:  # each event named once, on the top panel
        axes[0].annotate(event.event, (event.sim_time_s, 1.0), xycoords=("data", "axes fraction"), rotation=90,
                         fontsize=7, va="top", ha="right", color=EVENT_COLOURS.get(event.event, "#616161"))
    axes[2].set_xlabel("simulated time (s); dashed lines: events", fontsize=9)
    figure.tight_layout()
    return _svg(figure)
