"""The tuning study behind the controller parameter set (docs/tuning.md).

Section 3.1 of the paper tunes K_v and K_r first and then raises K_c until the path is close to
the wanted helix; it gives no traction frame. For each candidate (R_t, K_c, K_v) this runs the
paper's study at 12 m/s (no-failure run, rudder stuck at the four points with and without AFTC)
and fault-free runs at 8, 12 and 14 m/s with the +/-10 % perturbation (seeds 1-3) for the
detector's margin, and prints one markdown table row per candidate.

    python docs/tuning_study.py            # about 70 s per candidate on 2 cores
    python docs/tuning_study.py --detector # the project set's detection margin, 9 runs
    python docs/tuning_study.py --candidate 60,1.0,3.0,-0.9   # R_t,K_c,K_v[,K_r] instead
    python docs/tuning_study.py --yaw-loop # K_r's yaw-rate loop: crossover, phase margin

``--set COMPONENT.PARAMETER=VALUE`` (repeatable) applies to every run, e.g. the body-axis
aerodynamic data: ``--set aircraft.aero_data=aero_body_axes.json --set
controller.aero_data=aero_body_axes.json``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from fmus.common.aero import AeroData
from fmus.common.atmosphere import density
from fmus.common.parameters import Airframe
from orchestrator import simulate
from orchestrator.paper import reproduce

CANDIDATES = ((40, 0.6, 1.5), (50, 1.0, 3.0), (50, 1.5, 2.0), (55, 1.0, 3.0), (60, 1.0, 3.0),
              (60, 1.5, 2.0), (60, 1.5, 3.0), (70, 1.0, 3.0))
K_R = -0.6  # Table 3


def candidate(text: str) -> tuple[float, ...]:
    """``R_t,K_c,K_v[,K_r]`` (K_r: Table 3's -0.6 s when left out)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in (3, 4):
        raise argparse.ArgumentTypeError(f"{text!r}: expected R_t,K_c,K_v or R_t,K_c,K_v,K_r")
    return values if len(values) == 4 else (*values, K_R)


def margin(overrides: list[str]) -> tuple[float, int]:
    """Largest filtered R_2-norm after arming over 9 fault-free runs, and their false alarms."""
    peak, alarms = 0.0, 0
    for wind in (8.0, 12.0, 14.0):
        for seed in (1, 2, 3):
            r = simulate(fault="none", stop_time=60.0, wind=wind, seed=seed, overrides=overrides,
                         plots=False, progress=False, keep_files=False)
            armed = r.results["time"] >= 15.0
            peak = max(peak, float(r.results["controller.residual_filtered"][armed].max()))
            alarms += bool(r.summary["false_alarm"])
    return peak, alarms


def detector(extra: list[str]) -> None:
    """Start-up transient and margin of the project's parameter set, fault-free, 60 s."""
    print("| wind (m/s) | seed | peak R2 before 15 s | last time above 8 rad/s2 (s) | "
          "peak R2 after 15 s | margin to 10 | false alarm |")
    print("|---|---|---|---|---|---|---|")
    for wind in (8.0, 12.0, 14.0):
        for seed in (1, 2, 3):
            r = simulate(fault="none", stop_time=60.0, wind=wind, seed=seed, overrides=extra,
                         plots=False, progress=False, keep_files=False)
            t, f = r.results["time"], r.results["controller.residual_filtered"]
            early, late = t < 15.0, t >= 15.0
            above = t[early & (f > 8.0)]
            print(f"| {wind:.0f} | {seed} | {f[early].max():.1f} | "
                  f"{above.max() if len(above) else '-'} | {f[late].max():.2f} | "
                  f"{10.0 - f[late].max():.2f} | {r.summary['false_alarm']} |", flush=True)


def yaw_loop(k_r: float, aero: AeroData, airspeed: float = 39.3, alpha_deg: float = 7.8,
             altitude: float = 115.0, servo_tau: float = 0.02, period: float = 0.01
             ) -> tuple[float, float]:
    """Crossover frequency (rad/s) and phase margin (deg) of the rudder's yaw-rate loop, the
    cascade design view of section 3.1: L(s) = K_r N_dr / (J_zz s - N_r) / (tau s + 1)
    e^(-1.5 T s) (yaw axis alone; the control period T as one sample of delay plus the
    zero-order hold's half), N_dr = qbar S b C_n,dr, N_r = qbar S b C_n,r b / 2V, at the
    reference run's mean flight condition from 15 s to the fault at 35 s."""
    a, alpha = Airframe(), math.radians(alpha_deg)
    qsb = 0.5 * density(altitude) * airspeed**2 * a.S * a.b
    n_dr = qsb * aero.derivative("Cn_dr", alpha)
    n_r = qsb * aero.derivative("Cn_r", alpha) * a.b / (2.0 * airspeed)
    w = np.logspace(-1, 3, 40001)
    s = 1j * w
    loop = k_r * n_dr / (a.Jzz * s - n_r) / (servo_tau * s + 1.0) * np.exp(-1.5 * period * s)
    i = int(np.argmax(np.abs(loop) < 1.0))
    return float(w[i]), 180.0 + math.degrees(float(np.unwrap(np.angle(loop))[i]))


def yaw_loops() -> None:
    """The yaw-rate loop for Table 3's K_r and larger gains, for both data sets, at
    :func:`yaw_loop`'s flight condition, measured again here from the reference run."""
    r = simulate(fault="none", stop_time=35.0, plots=False, progress=False, keep_files=False)
    res = r.results
    window = (res["time"] >= 15.0) & (res["time"] <= 35.0)
    mean = {k: float(np.mean(res[f"aircraft.{k}"][window])) for k in ("airspeed", "alpha",
                                                                       "altitude")}
    print(f"flight condition used: 39.3 m/s, alpha 7.8 deg, 115 m; the reference run's mean from "
          f"15 s to 35 s: {mean['airspeed']:.2f} m/s, alpha {math.degrees(mean['alpha']):.2f} "
          f"deg, {mean['altitude']:.1f} m\n")
    print("| data set | K_r (s) | crossover (rad/s) | phase margin (deg) |")
    print("|---|---|---|---|")
    for name in ("aero_default.json", "aero_body_axes.json"):
        aero = AeroData.load(name)
        for k_r in (-0.6, -0.75, -0.9, -1.2):
            wc, pm = yaw_loop(k_r, aero)
            print(f"| {name} | {k_r:g} | {wc:.1f} | {pm:.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", action="store_true",
                        help="the project set's detection margin (9 fault-free runs)")
    parser.add_argument("--set", dest="extra", action="append", default=[],
                        metavar="COMPONENT.PARAMETER=VALUE", help="applied to every run")
    parser.add_argument("--yaw-loop", action="store_true",
                        help="crossover and phase margin of the rudder's yaw-rate loop")
    parser.add_argument("--candidate", dest="candidates", action="append", type=candidate,
                        metavar="R_t,K_c,K_v[,K_r]",
                        help="a candidate to study instead of the built-in grid (repeatable)")
    args = parser.parse_args()
    if args.detector:
        detector(args.extra)
        return
    if args.yaw_loop:
        yaw_loops()
        return
    print("| R_t | K_c | K_v | K_r | radius (m) | RMS error (m) | loop (s) | loops in 60 s | "
          "peak R2 (false alarms / 9) | AFTC avg / max (m), I-IV | no AFTC avg (m), I-IV | "
          "detection delay (s), I-IV |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r_t, k_c, k_v, k_r in args.candidates or [(*c, K_R) for c in CANDIDATES]:
        ov = [f"controller.radius={r_t:g}", f"controller.k_c={k_c:g}", f"controller.k_v={k_v:g}",
              f"controller.k_r={k_r:g}", *args.extra]
        with tempfile.TemporaryDirectory() as tmp:
            t = reproduce(Path(tmp), workers=2, variants=False, overrides=tuple(ov),
                          log=lambda *a: None)
        nominal = simulate(fault="none", stop_time=60.0, overrides=ov, plots=False,
                           progress=False, keep_files=False).summary
        peak, alarms = margin(ov)
        rows = {(r["position"], r["aftc"]): r for r in t["rows"]}
        order = ("bottom", "ascending", "top", "descending")
        aftc = ", ".join(f"{rows[(p, True)]['avg_distance_m']:.1f}/"
                         f"{rows[(p, True)]['max_distance_m']:.1f}" for p in order)
        none = ", ".join(f"{rows[(p, False)]['avg_distance_m']:.0f}" for p in order)
        delays = ", ".join("-" if rows[(p, True)]["detection_delay_s"] is None else
                           f"{rows[(p, True)]['detection_delay_s']:.2f}" for p in order)
        if t["no_failure"]["false_alarm"]:  # the recovery engaged in the no-failure run itself
            aftc, delays = "flag in the no-failure run", "-"
        print(f"| {r_t:g} | {k_c:g} | {k_v:g} | {k_r:g} | {nominal['mean_radius_m']:.1f} | "
              f"{nominal['radius_rms_error_m']:.1f} | {nominal['loop_period_s']:.2f} | "
              f"{nominal['loops_completed']} | {peak:.1f} ({alarms}) | {aftc} | {none} | "
              f"{delays} |", flush=True)


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
