"""Plots of one run: 3-D trajectory, altitude, rudder, tether force, reel-out speed, R_2-norm,
rotor speeds. Each is its own PNG in the run's folder."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

RPM = 60.0 / (2.0 * math.pi)
DEG = 180.0 / math.pi


def _mark_events(ax, summary: dict) -> None:
    fault = summary.get("fault")
    if fault:
        ax.axvline(fault["time_s"], color="tab:red", ls="--", lw=1, label="fault")
    if summary.get("fault_detected_time_s") is not None:
        ax.axvline(summary["fault_detected_time_s"], color="tab:purple", ls=":", lw=1.2,
                   label="detected")


def _series(res, summary, out: Path, name: str, ylabel: str, curves, title: str,
            hline=None) -> Path:
    fig, ax = plt.subplots(figsize=(8, 3.2), constrained_layout=True)
    for y, label, style in curves:
        ax.plot(res["time"], y, style, lw=1.0, label=label)
    if hline is not None:
        ax.axhline(hline[0], color="k", lw=0.8, ls="-.", label=hline[1])
    _mark_events(ax, summary)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    path = out / f"{name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trajectory_3d(runs: list[tuple[np.ndarray, str, dict]], path: Path, title: str,
                  tether_from: np.ndarray | None = None) -> Path:
    """3-D view (X downwind, Y, height) of one or more trajectories."""
    fig = plt.figure(figsize=(7, 6), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    for res, label, style in runs:
        ax.plot(res["aircraft.x"], res["aircraft.y"], -res["aircraft.z"], label=label, **style)
    if tether_from is not None and "tether.node_1_x" in tether_from.dtype.names:
        res = tether_from
        for i in np.linspace(0, len(res) - 1, 4).astype(int):
            xs = [0.0] + [res[f"tether.node_{k}_x"][i] for k in range(1, 11)] + [
                res["aircraft.x"][i]]
            ys = [0.0] + [res[f"tether.node_{k}_y"][i] for k in range(1, 11)] + [
                res["aircraft.y"][i]]
            zs = [0.0] + [-res[f"tether.node_{k}_z"][i] for k in range(1, 11)] + [
                -res["aircraft.z"][i]]
            ax.plot(xs, ys, zs, color="0.6", lw=0.6)
    ax.scatter([0], [0], [0], color="k", s=20, label="ground station")
    ax.set_xlabel("X downwind (m)")
    ax.set_ylabel("Y (m)")
    ax.set_zlabel("height (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(res: np.ndarray, summary: dict, out: Path) -> list[Path]:
    """Write the standard plots of a run into ``out``; returns their paths."""
    out = Path(out)
    paths = [trajectory_3d([(res, "aircraft", {"lw": 0.9})], out / "trajectory.png",
                           "Trajectory (tether at four instants)", tether_from=res)]
    h_min = summary.get("h_min_m")
    paths.append(_series(res, summary, out, "altitude", "height (m)",
                         [(-res["aircraft.z"], "aircraft", "-")], "Altitude",
                         hline=(h_min / 2, "h_min / 2") if h_min else None))
    paths.append(_series(res, summary, out, "rudder", "deflection (deg)",
                         [(res["controller.rudder_cmd"] * DEG, "commanded", "-"),
                          (res["aircraft.rudder"] * DEG, "applied", "--")], "Rudder"))
    paths.append(_series(res, summary, out, "tether_force", "force (N)",
                         [(res["tether.ground_force"], "|F_tGS| at the winch", "-"),
                          (res["tether.aircraft_force"], "|F_t| at the aircraft", "-")],
                         "Tether force", hline=(summary.get("force_setpoint_N"), "F_ref")))
    paths.append(_series(res, summary, out, "reel_out_speed", "speed (m/s)",
                         [(res["winch.speed"], "v_t", "-"),
                          (res["controller.reel_speed_ref"], "v_t_ref", "--")],
                         "Reel-out speed"))
    paths.append(_series(res, summary, out, "residual", "R_2-norm (rad/s^2)",
                         [(res["controller.residual_norm"], "raw", "-"),
                          (res["controller.residual_filtered"], "filtered", "-")],
                         "Fault-detection residual", hline=(10.0, "threshold")))
    paths.append(_series(res, summary, out, "rotor_speeds", "speed (rpm)",
                         [(res[f"aircraft.rotor_{i}_speed"] * RPM, f"rotor {i}", "-")
                          for i in range(1, 5)], "Rotor speeds"))
    return paths
