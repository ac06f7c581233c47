"""The tuning study behind the controller parameter set (docs/tuning.md).

Section 3.1 of the paper tunes K_v and K_r first and then raises K_c until the path is close to
the wanted helix; it gives no traction frame. For each candidate (R_t, K_c, K_v) this runs the
paper's study at 12 m/s (no-failure run, rudder stuck at the four points with and without AFTC)
and fault-free runs at 8, 12 and 14 m/s with the +/-10 % perturbation (seeds 1-3) for the
detector's margin, and prints one markdown table row per candidate.

    python docs/tuning_study.py            # about 2 minutes per candidate on 2 cores
    python docs/tuning_study.py --detector # the project set's detection margin, 9 runs

``--set COMPONENT.PARAMETER=VALUE`` (repeatable) applies to every run, e.g. the body-axis
aerodynamic data: ``--set aircraft.aero_data=aero_body_axes.json --set
controller.aero_data=aero_body_axes.json``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from orchestrator import simulate
from orchestrator.paper import reproduce

CANDIDATES = ((40, 0.6, 1.5), (50, 1.0, 3.0), (50, 1.5, 2.0), (55, 1.0, 3.0), (60, 1.0, 3.0),
              (60, 1.5, 2.0), (60, 1.5, 3.0), (70, 1.0, 3.0))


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


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", action="store_true",
                        help="the project set's detection margin (9 fault-free runs)")
    parser.add_argument("--set", dest="extra", action="append", default=[],
                        metavar="COMPONENT.PARAMETER=VALUE", help="applied to every run")
    args = parser.parse_args()
    if args.detector:
        detector(args.extra)
        return
    print("| R_t | K_c | K_v | radius (m) | RMS error (m) | loop (s) | loops in 60 s | peak R2 "
          "(false alarms / 9) | AFTC avg / max (m), I-IV | no AFTC avg (m), I-IV | "
          "detection delay (s), I-IV |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r_t, k_c, k_v in CANDIDATES:
        ov = [f"controller.radius={r_t}", f"controller.k_c={k_c}", f"controller.k_v={k_v}",
              *args.extra]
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
        print(f"| {r_t} | {k_c} | {k_v} | {nominal['mean_radius_m']:.1f} | "
              f"{nominal['radius_rms_error_m']:.1f} | {nominal['loop_period_s']:.2f} | "
              f"{nominal['loops_completed']} | {peak:.1f} ({alarms}) | {aftc} | {none} | "
              f"{delays} |", flush=True)


if __name__ == "__main__":
    main()
