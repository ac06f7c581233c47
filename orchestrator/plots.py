"""Plots of one run: 3-D trajectory, altitude, rudder, tether force, reel-out speed, R_2-norm,
rotor speeds, and with a reference run (--reference) the distance to it. Each is its own PNG
in the run's folder."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes

    from .summary import Columns

RPM = 60.0 / (2.0 * math.pi)
DEG = 180.0 / math.pi


# How every plot (and the paper's figures) marks the events of a run, and the time before the
# detector is armed.
EVENT_STYLES = {"fault": {"color": "tab:red", "ls": "--"},
                "detected": {"color": "tab:purple", "ls": ":"},
                "ground contact": {"color": "black", "ls": "-"}}
NOT_ARMED = {"color": "0.9", "label": "detector not armed yet"}


def _events(summary: dict) -> list[tuple[float, str, dict]]:
    """(time, label, style) of the fault and its detection, as every plot marks them."""
    out = []
    end = summary.get("sim_time_s")
    fault = summary.get("fault")
    if fault and (end is None or fault["time_s"] <= end):  # not a fault after the end
        out.append((fault["time_s"], "fault", EVENT_STYLES["fault"]))
    if summary.get("fault_detected_time_s") is not None:
        out.append((summary["fault_detected_time_s"], "detected", EVENT_STYLES["detected"]))
    if summary.get("ground_contact_time_s") is not None:
        out.append((summary["ground_contact_time_s"], "ground contact",
                    EVENT_STYLES["ground contact"]))
    return out


def _finish(ax: Axes, summary: dict, ylabel: str, title: str,
            xlim: tuple[float, float] | None = None) -> None:
    for t, label, style in _events(summary):
        if xlim is None or xlim[0] < t < xlim[1]:  # one on an edge would hide under the spine
            ax.axvline(t, lw=1.2, label=f"{label} ({t:.2f} s)", **style)
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.set_xlabel("time (s)")


def _series(res: np.ndarray, summary: dict, out: Path, name: str, ylabel: str,
            curves: list[tuple[np.ndarray, str, str]], title: str,
            hlines: Sequence[tuple[float | None, str, str]] = (),
            shade: tuple[float | None, str] | None = None) -> Path:
    fig, ax = plt.subplots(figsize=(9, 3.2), constrained_layout=True)
    if shade is not None and shade[0] is not None:  # (until, label): a span from the start
        ax.axvspan(float(res["time"][0]), min(shade[0], float(res["time"][-1])),
                   color=NOT_ARMED["color"], label=shade[1])
    for y, label, style in curves:
        ax.plot(res["time"], y, style, lw=1.0, label=label)
    for value, label, style in hlines:
        if value is not None and math.isfinite(value):
            ax.axhline(value, color="k", lw=0.9, ls=style, label=label)
    _finish(ax, summary, ylabel, title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    path = out / f"{name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _moving_mean(t: np.ndarray, y: np.ndarray, window: float) -> np.ndarray:
    """Centred moving mean over ``window`` seconds (fewer samples at the ends)."""
    n = max(1, round(float(window / np.median(np.diff(t))))) if len(t) > 1 else 1
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(len(y))
    lo, hi = np.clip(i - n // 2, 0, len(y)), np.clip(i + n - n // 2, 0, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


# Rotors 1/2 and 3/4 (diagonal pairs) turn at almost the same speed: wide solid under thin dashed.
ROTOR_STYLE = {1: ("#9ecae1", "-", 3.0), 2: ("#08519c", "--", 1.1),
               3: ("#fdae6b", "-", 3.0), 4: ("#a63603", "--", 1.1)}


def rotor_speeds(res: np.ndarray, summary: dict, out: Path, window: float = 0.5,
                 zoom: float = 2.0) -> Path:
    """Rotor speeds: raw (faint) with a moving mean over the run and, once the rotors run
    after a detection, the raw speeds over ``zoom`` seconds from the detection."""
    t = res["time"]
    w = {i: res[f"aircraft.rotor_{i}_speed"] * RPM for i in range(1, 5)}
    det = summary.get("fault_detected_time_s")
    spin = det is not None and max(float(v[t >= det].max(initial=0.0)) for v in w.values()) > 1.0
    fig, axes = plt.subplots(2 if spin else 1, 1, figsize=(9, 6.4 if spin else 3.2),
                             constrained_layout=True, squeeze=False)
    ax = axes[0, 0]
    for i, y in w.items():
        color, ls, lw = ROTOR_STYLE[i]
        ax.plot(t, y, color=color, lw=0.4, alpha=0.3)
        ax.plot(t, _moving_mean(t, y, window), color=color, ls=ls, lw=lw,
                label=f"rotor {i}, {window:g} s mean")
    ax.plot([], [], color="0.5", lw=0.4, alpha=0.5, label="raw (faint)")
    still = max(float(v.max(initial=0.0)) for v in w.values()) < 1.0
    _finish(ax, summary, "speed (rpm)", "Rotor speeds " + (
        "(still for the whole run)" if still else "(pairs 1/2 and 3/4 nearly overlap)"))
    if still:
        ax.set_ylim(-100.0, 1000.0)
    if spin:
        ax.axvspan(det, det + zoom, color="0.85", zorder=0, label="zoomed below")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    if spin:
        ax = axes[1, 0]
        m = (t >= det - 0.1 * zoom) & (t <= det + zoom)
        for i, y in w.items():
            color, ls, lw = ROTOR_STYLE[i]
            ax.plot(t[m], y[m], color=color, ls=ls, lw=lw, label=f"rotor {i}")
        _finish(ax, summary, "speed (rpm)",
                f"Raw speeds, {zoom:g} s from the detection (K_u allocation, near bang-bang)",
                xlim=(t[m][0], t[m][-1]))
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    path = out / "rotor_speeds.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectory_3d(runs: list[tuple[Columns, str, dict]], path: Path, title: str,
                  tether_from: np.ndarray | None = None, summary: dict | None = None) -> Path:
    """3-D view (X downwind, Y, height) of one or more trajectories; with ``summary``, the
    aircraft's position (on ``tether_from`` or the first run) at the fault and its detection."""
    fig = plt.figure(figsize=(7, 6), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    for res, label, style in runs:
        ax.plot(res["aircraft.x"], res["aircraft.y"], -res["aircraft.z"], label=label, **style)
    if tether_from is not None and "tether.node_1_x" in tether_from.dtype.names:
        res = tether_from
        instants = np.linspace(0, len(res) - 1, 4).astype(int)
        times = ", ".join(f"{res['time'][j]:.0f}" for j in instants)
        for n, i in enumerate(instants):
            xs = [0.0] + [res[f"tether.node_{k}_x"][i] for k in range(1, 11)] + [
                res["aircraft.x"][i]]
            ys = [0.0] + [res[f"tether.node_{k}_y"][i] for k in range(1, 11)] + [
                res["aircraft.y"][i]]
            zs = [0.0] + [-res[f"tether.node_{k}_z"][i] for k in range(1, 11)] + [
                -res["aircraft.z"][i]]
            ax.plot(xs, ys, zs, color="0.3", lw=1.0, ls="--", marker=".", ms=3,
                    label=f"tether at t = {times} s" if n == 0 else None)
    track = tether_from if tether_from is not None else runs[0][0]
    marker = {"fault": "X", "detected": "D", "ground contact": "v"}
    for t, label, style in _events(summary or {}):
        if t > track["time"][-1]:  # a fault after the end of the run is not injected
            continue
        i = min(int(np.searchsorted(track["time"], t)), len(track["time"]) - 1)
        ax.scatter([track["aircraft.x"][i]], [track["aircraft.y"][i]], [-track["aircraft.z"][i]],
                   color=style["color"], marker=marker[label], s=60, depthshade=False,
                   label=f"{label} ({t:.2f} s)", zorder=5)
    ax.scatter([0], [0], [0], color="k", s=20, label="ground station")
    ax.set_xlabel("X downwind (m)")
    ax.set_ylabel("Y (m)")
    ax.set_zlabel("height (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reference_plot(res: Columns, ref: Columns, summary: dict, out: Path) -> Path:
    """A run against its reference run: both altitudes, and over the comparison window
    (``reference_window_s``) the distance |p - p_ref| with its parts along and across the
    ground station's line of sight (:func:`~orchestrator.summary.deviation_from_reference`)."""
    from .summary import deviation_from_reference

    t0, t1 = summary["reference_window_s"]
    dev = deviation_from_reference(res, ref, t0, t1 - t0)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.4), constrained_layout=True)
    top.axvspan(t0, t1, color="0.92", label="comparison window")
    top.plot(ref["time"], -ref["aircraft.z"], color="0.45", ls="--", lw=1.0, label="reference")
    top.plot(res["time"], -res["aircraft.z"], lw=1.0, label="this run")
    _finish(top, summary, "height (m)", f"Altitude, against {Path(summary['reference']).name}")
    top.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    bottom.plot(dev["time"], dev["distance"], lw=1.2, label="|p - p_ref|")
    bottom.plot(dev["time"], dev["radial"], "--", lw=1.0,
                label="along the line of sight\n(+ further out)")
    bottom.plot(dev["time"], dev["cross"], ":", lw=1.0, label="across it")
    bottom.axhline(summary["avg_distance_to_reference_m"], color="k", lw=0.9, ls="-.",
                   label="average")
    _finish(bottom, summary, "distance (m)",
            f"Distance to the reference at equal times: average "
            f"{summary['avg_distance_to_reference_m']:.1f} m, maximum "
            f"{summary['max_distance_to_reference_m']:.1f} m", xlim=(t0, t1))
    fault = summary.get("fault")
    if fault and math.isclose(fault["time_s"], t0):  # its line would be the left spine
        bottom.set_xlabel(f"time (s), from the fault ({t0:.2f} s)")
    bottom.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    path = out / "reference.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


RUN_PLOTS = ("trajectory.png", "altitude.png", "rudder.png", "tether_force.png",
             "reel_out_speed.png", "residual.png", "rotor_speeds.png",
             "reference.png")  # what plot_run writes


def plot_run(res: np.ndarray, summary: dict, out: Path,
             reference: Columns | None = None) -> list[Path]:
    """Write the standard plots of a run into ``out``; returns their paths. With the results
    of its ``reference`` run, the trajectory shows it too and reference.png compares them."""
    out = Path(out)
    runs = [(res, "aircraft", {"lw": 0.9})]
    if reference is not None:
        runs.append((reference, "reference run", {"lw": 0.7, "color": "0.55", "ls": "--"}))
    paths = [trajectory_3d(runs, out / "trajectory.png", "Trajectory", tether_from=res,
                           summary=summary)]
    h_min = summary.get("h_min_m")
    h_lines = [] if h_min is None else [(h_min, "h_min (traction frame)", "-.")]
    paths.append(_series(res, summary, out, "altitude", "height (m)",
                         [(-res["aircraft.z"], "aircraft", "-")], "Altitude", hlines=h_lines))
    paths.append(_series(res, summary, out, "rudder", "deflection (deg)",
                         [(res["controller.rudder_cmd"] * DEG, "commanded", "-"),
                          (res["aircraft.rudder"] * DEG, "applied", "--")], "Rudder"))
    paths.append(_series(res, summary, out, "tether_force", "force (N)",
                         [(res["tether.ground_force"], "|F_tGS| at the winch", "-"),
                          (res["tether.aircraft_force"], "|F_t| at the aircraft", "-")],
                         "Tether force",
                         hlines=[(summary.get("force_setpoint_N"), "F_ref", "-.")]))
    paths.append(_series(res, summary, out, "reel_out_speed", "speed (m/s)",
                         [(res["winch.speed"], "v_t", "-"),
                          (res["controller.reel_speed_ref"], "v_t_ref", "--")],
                         "Reel-out speed"))
    paths.append(_series(res, summary, out, "residual", "R_2-norm (rad/s^2)",
                         [(res["controller.residual_norm"], "raw", "-"),
                          (res["controller.residual_filtered"], "filtered", "-")],
                         "Fault-detection residual",
                         hlines=[(summary.get("residual_threshold"), "threshold", "-.")],
                         shade=(summary.get("detector_armed_s"), NOT_ARMED["label"])))
    paths.append(rotor_speeds(res, summary, out))
    if reference is not None and summary.get("reference_window_s"):
        paths.append(reference_plot(res, reference, summary, out))
    return paths
