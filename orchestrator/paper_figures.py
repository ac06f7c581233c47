"""Figures 8-17 of the paper, drawn from this co-simulation's runs."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .plots import EVENT_STYLES, NOT_ARMED, trajectory_3d

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

DEG = 180.0 / math.pi
REF_STYLE = {"color": "0.55", "lw": 3.0}
# The two failure runs fly alike up to the detection, and their stuck rudders stay alike after
# it (Fig 8): the run with AFTC dashed over the wider one without, so both show where they meet.
SCENARIOS = (("no failure", REF_STYLE),
             ("failure without AFTC", {"color": "tab:red", "lw": 1.8}),
             ("failure with AFTC", {"color": "k", "lw": 1.0, "ls": (0, (4, 2))}))
TARGET_M = 10.0  # the project's acceptance target: with AFTC, average and maximum at most 10 m
POINT_COLORS = {"I": "tab:blue", "II": "tab:orange", "III": "tab:green", "IV": "tab:purple"}


def _save(fig: Figure, path: Path) -> None:
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _events(ax: Axes, fault_time: float, detected: float | None, label: bool = True) -> None:
    """The fault and its detection (the rotors take over), marked as a run's plots mark them."""
    for t, name in ((fault_time, "fault"), (detected, "detected")):
        if t is not None:
            ax.axvline(t, lw=1.4, label=f"{name} ({t:.2f} s)" if label else None,
                       **EVENT_STYLES[name])


def _three(out: Path, name: str, title: str, ylabel: str,
           series: list[tuple[np.ndarray, np.ndarray]], fault_time: float,
           hline: tuple[float, str] | None = None, detected: float | None = None,
           armed: float | None = None) -> None:
    """The three scenarios; with ``detected`` its line, with ``armed`` the time before it
    shaded as the detector's not armed, as in a run's residual.png."""
    fig, ax = plt.subplots(figsize=(9.6, 3.4), constrained_layout=True)
    if armed is not None:
        ax.axvspan(float(series[0][0][0]), armed, color=NOT_ARMED["color"],
                   label=NOT_ARMED["label"], zorder=0)
    for (label, style), (t, y) in zip(SCENARIOS, series, strict=True):
        ax.plot(t, y, label=label, **style)
    if hline is not None:
        ax.axhline(hline[0], color="tab:brown", ls="-.", lw=1, label=hline[1])
    _events(ax, fault_time, detected)
    ax.set(xlabel="time (s)", ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside right upper", fontsize=8)  # inside, it covered a trough or a peak
    _save(fig, out / name)


def draw_all(out: Path, ref: dict, runs: dict, table: list[dict], points: dict,
             period: float, summaries: dict | None = None) -> None:
    """Write fig08 ... fig17 into ``out``; ``summaries`` (keyed as ``runs``) give Figs 11 and
    13 the AFTC run's detection time and the time its detector is armed."""
    out = Path(out)
    tf = points["bottom"]
    no_aftc = runs.get(("project", "I", "bottom", False))
    aftc = runs.get(("project", "I", "bottom", True))
    if no_aftc is None or aftc is None:
        return
    s = (summaries or {}).get(("project", "I", "bottom", True), {})
    detected, armed = s.get("fault_detected_time_s"), s.get("detector_armed_s")
    three = (ref, no_aftc, aftc)
    _three(out, "fig08_rudder.png", "Fig. 8: rudder deflection", "delta_r (deg)",
           [(r["time"], r["aircraft.rudder"] * DEG) for r in three], tf)
    _three(out, "fig10_altitude.png", "Fig. 10: altitude", "height (m)",
           [(r["time"], -r["aircraft.z"]) for r in three], tf)
    _three(out, "fig11_residual.png", "Fig. 11: filtered R_2-norm of the residuals",
           "R_2-norm (rad/s^2)", [(r["time"], r["controller.residual_filtered"]) for r in three],
           tf, hline=(s.get("residual_threshold", 10.0), "threshold"), detected=detected,
           armed=armed)
    trajectory_3d([(ref, "no failure", REF_STYLE),
                   (no_aftc, "rudder failure, no AFTC", {"color": "k", "lw": 0.8})],
                  out / "fig09_trajectory_no_aftc.png", "Fig. 9: without AFTC")
    trajectory_3d([(ref, "no failure", REF_STYLE),
                   (aftc, "rudder failure, AFTC", {"color": "k", "lw": 0.8})],
                  out / "fig12_trajectory_aftc.png", "Fig. 12: with AFTC")

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, constrained_layout=True)
    t = aftc["time"]
    for ax, axis in zip(axes, "xyz", strict=True):
        ax.plot(t, aftc[f"aircraft.surface_moment_{axis}"], label="surfaces", lw=1.0)
        ax.plot(t, aftc[f"controller.desired_moment_{axis}"], label="desired M_d", lw=1.0)
        ax.plot(t, aftc[f"aircraft.rotor_moment_{axis}"], label="rotors", lw=0.8)
        _events(ax, tf, detected, label=ax is axes[0])
        ax.set_ylabel(f"M_{axis} (N m)")
        ax.grid(alpha=0.3)
    axes[0].set_title("Fig. 13: moments about the body axes, rudder failure with AFTC")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", fontsize=8,
               ncol=5)  # below the panels: inside one, five entries cover its curves
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(tf - 5, min(t[-1], tf + 25))
    _save(fig, out / "fig13_moments.png")

    for aftc_on, fig_no in ((False, 14), (True, 15)):
        fig, ax = plt.subplots(figsize=(8, 3.6), constrained_layout=True)
        ax.plot(ref["time"], -ref["aircraft.z"], label="no failure", **REF_STYLE)
        for label, name in (("I", "bottom"), ("II", "ascending"), ("III", "top"),
                            ("IV", "descending")):
            r = runs.get(("project", label, name, aftc_on))
            if r is not None:
                ax.plot(r["time"], -r["aircraft.z"], color=POINT_COLORS[label], lw=1.0,
                        label=f"{label} {name} ({points[name]:.2f} s)")
        ax.set(xlabel="time (s)", ylabel="height (m)",
               title=f"Fig. {fig_no}: altitude, rudder fault {'with' if aftc_on else 'without'}"
                     " AFTC")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
        _save(fig, out / f"fig{fig_no}_altitude_{'aftc' if aftc_on else 'no_aftc'}.png")

    for aftc_on, fig_no in ((False, 16), (True, 17)):
        rows = [r for r in table if r["aftc"] == aftc_on and "avg_distance_m" in r]
        fig, ax = plt.subplots(figsize=(6, 3.4), constrained_layout=True)
        x = np.arange(len(rows))
        for dx, key, label in ((-0.2, "avg_distance_m", "average"),
                               (0.2, "max_distance_m", "maximum")):
            bars = ax.bar(x + dx, [r[key] for r in rows], 0.4, label=label)
            # the values, as Figs 16 and 17 stand side by side on scales 8 times apart; on
            # white, so the target line does not run through them
            ax.bar_label(bars, fmt="%.1f", fontsize=7, padding=2,
                         bbox={"fc": "white", "ec": "none", "pad": 0.5})
        ax.axhline(TARGET_M, color="k", ls="--", lw=1.0, zorder=0.9,  # behind the bars
                   label=f"project target with AFTC: at most {TARGET_M:g} m")
        top = max([TARGET_M, *(r[k] for r in rows for k in ("avg_distance_m", "max_distance_m"))])
        ax.set_ylim(0.0, 1.3 * top)  # room for the values and the legend above the bars
        ax.set_xticks(x, [f"{r['point']}\n{r['position']}" for r in rows])
        ax.set(ylabel="distance (m)",
               title=f"Fig. {fig_no}: distance to the no-failure path over one loop "
                     f"({period:.1f} s), {'with' if aftc_on else 'without'} AFTC")
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3, axis="y")
        handles, labels = ax.get_legend_handles_labels()  # the bars first, then the target
        ax.legend(handles[1:] + handles[:1], labels[1:] + labels[:1], fontsize=8, ncol=3,
                  loc="upper center")
        _save(fig, out / f"fig{fig_no}_distance_{'aftc' if aftc_on else 'no_aftc'}.png")
