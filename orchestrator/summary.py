"""Figures of merit of a run (summary.json), computed from its recorded results.

Loop and radius figures use the controller's position in the traction frame: the phase
atan2(M, L), unwrapped, counts loops; the first full loop ends when the phase has turned 2 pi from
its start, and the window runs from there to the fault (or to the end of the run).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

RPM = 60.0 / (2.0 * math.pi)
Columns = np.ndarray | Mapping[str, np.ndarray]
"""Time series by column name: a structured results array or a dict of column arrays."""


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


def loop_phase(res: np.ndarray) -> np.ndarray:
    """Unwrapped angle of the aircraft around the helix axis (rad, increasing when looping)."""
    return np.unwrap(np.arctan2(res["controller.pos_M"], res["controller.pos_L"]))


def first_loop_end(res: np.ndarray) -> int | None:
    """Index at which the first full loop is complete."""
    ph = loop_phase(res)
    return _first(np.abs(ph - ph[0]) >= 2.0 * math.pi)


def detection_time(res: np.ndarray) -> float | None:
    """Time the controller's fault flag rose, or None."""
    i = _first(res["controller.fault_detected"] > 0.5)
    if i is None:
        return None
    t_flag = float(res["controller.fault_time"][i])
    return t_flag if t_flag >= 0.0 else float(res["time"][i])


AWES_COLUMNS = ("controller.pos_L", "controller.pos_M", "controller.distance",
                "controller.fault_detected", "controller.fault_time",
                "controller.residual_filtered", "aircraft.z", "tether.ground_force", "winch.speed",
                "aircraft.rotor_1_speed")


def summarize(res: np.ndarray, *, radius: float, h_min: float, force_ref: float,
              fault: dict | None, armed_from: float | None = None) -> dict:
    """The run's figures (SI units, rotor speeds in rpm); {} for a system without the AWES
    components (a user's own structure still runs, it just gets no traction-phase figures)."""
    if any(c not in res.dtype.names for c in AWES_COLUMNS):
        return {}
    t = res["time"]
    n = len(t)
    out: dict[str, object] = {}
    fault_time = fault["time_s"] if fault else None
    detected = detection_time(res)
    out["fault_detected_time_s"] = detected
    out["false_alarm"] = bool(detected is not None and (fault_time is None
                                                        or detected < fault_time))
    out["detection_delay_s"] = (None if detected is None or out["false_alarm"]
                                else detected - fault_time)  # a flag before the fault: none
    i1 = first_loop_end(res)
    end = n if fault_time is None else int(np.searchsorted(t, fault_time, side="left"))
    ph = loop_phase(res)
    alt = -res["aircraft.z"]
    out["min_altitude_m"] = float(alt.min()) if n else None
    after = t >= fault_time if fault_time is not None else np.zeros(n, bool)
    out["min_altitude_after_fault_m"] = float(alt[after].min()) if after.any() else None
    out["radius_setpoint_m"] = radius
    out["h_min_m"] = h_min
    out["force_setpoint_N"] = force_ref
    # from the end of the first loop to the end of the run, whether or not a fault came first
    out["min_altitude_after_first_loop_m"] = float(alt[i1:].min()) if i1 is not None else None
    if i1 is None or end - i1 < 2:
        out.update(loops_completed=0, loop_window_s=None, loop_period_s=None, mean_radius_m=None,
                   radius_rms_error_m=None, mean_ground_tether_force_N=None,
                   mean_reel_out_speed_mps=None, mean_mechanical_power_W=None)
    else:
        w = slice(i1, end)
        turned = abs(ph[end - 1] - ph[i1])
        d = res["controller.distance"][w]
        force = res["tether.ground_force"][w]
        speed = res["winch.speed"][w]
        out["loops_completed"] = int(turned // (2.0 * math.pi))
        out["loop_window_s"] = [float(t[i1]), float(t[end - 1])]
        out["loop_period_s"] = (float((t[end - 1] - t[i1]) * 2.0 * math.pi / turned)
                                if turned > 0 else None)
        out["mean_radius_m"] = float(d.mean())
        out["radius_rms_error_m"] = float(np.sqrt(np.mean((d - radius) ** 2)))
        out["mean_ground_tether_force_N"] = float(force.mean())
        out["mean_reel_out_speed_mps"] = float(speed.mean())
        out["mean_mechanical_power_W"] = float(np.mean(force * speed))
    rotors = np.column_stack([res[f"aircraft.rotor_{i}_speed"] for i in range(1, 5)])
    before = t < detected if detected is not None else np.ones(n, bool)
    out["max_rotor_speed_before_detection_rpm"] = (float(rotors[before].max() * RPM)
                                                   if before.any() else 0.0)
    out["max_rotor_speed_rpm"] = float(rotors.max() * RPM) if n else 0.0
    out["max_residual_filtered_before_fault"] = float(
        res["controller.residual_filtered"][:end].max()) if end else None
    armed = (t >= armed_from)[:end] if armed_from is not None else np.zeros(end, bool)
    out["max_residual_filtered_armed"] = float(  # the margin the detector has: armed, no fault
        res["controller.residual_filtered"][:end][armed].max()) if armed.any() else None
    return out


def deviation_from_reference(res: Columns, ref: Columns, t_from: float,
                             duration: float) -> dict[str, np.ndarray]:
    """Deviation p(t) - p_ref(t) over [t_from, t_from + duration], split for a tethered aircraft.

    Positions are compared at equal times on the reference's time points. A run that ended early
    (ground contact) is held at its last position for the rest of the window. Returns ``time``,
    ``distance`` |p - p_ref| (m), ``radial``, the part along the ground station's line of sight
    to the reference position (signed, m; positive further out: mostly the tether reeled out),
    and ``cross``, the part perpendicular to it (m; across the loop: radius and phase along it).
    """
    t = ref["time"]
    sel = (t >= t_from - 1e-9) & (t <= t_from + duration + 1e-9)
    if not sel.any():
        raise ValueError(f"the reference has no results between {t_from} s and "
                         f"{t_from + duration} s")
    if res["time"][0] > t_from + 1e-9:
        raise ValueError(f"the run starts after {t_from} s")
    tw = t[sel]
    p = np.column_stack([np.interp(tw, res["time"], res[f"aircraft.{a}"]) for a in "xyz"])
    q = np.column_stack([ref[f"aircraft.{a}"][sel] for a in "xyz"])
    d = p - q
    los = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    radial = np.einsum("ij,ij->i", d, los)
    return {"time": tw, "distance": np.linalg.norm(d, axis=1), "radial": radial,
            "cross": np.linalg.norm(d - radial[:, None] * los, axis=1)}


def distance_to_reference(res: Columns, ref: Columns, t_from: float,
                          duration: float) -> tuple[float, float]:
    """Average and maximum |p(t) - p_ref(t)| over [t_from, t_from + duration] (m), at equal
    times (see :func:`deviation_from_reference`)."""
    d = deviation_from_reference(res, ref, t_from, duration)["distance"]
    return float(d.mean()), float(d.max())
