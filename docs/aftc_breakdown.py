"""What the distance kept by the AFTC is made of (docs/results.md, "Why not within 10 m").

Runs the study's no-failure run and its four AFTC fault runs (12 m/s, seed 1, the project's
parameter set, rudder stuck at 0 deg at the four points of the loop) and prints four markdown
tables:

1. per fault point: the average and maximum distance at equal times over one loop from the
   fault, split at the maximum into the part along the ground station's line of sight (further
   out: tether reeled out) and the part across it, and the extra tether reeled out by the end;
2. per fault point: the flight condition from 1 s after detection to the end of that window,
   against the same window of the no-failure run;
3. the roll and yaw moment balance in that window at the bottom point: the terms of eq (9),
   the surfaces and the rotors, averaged;
4. per fault point, the recovery as Fig 13 shows it: the largest desired yaw moment M_d,z in
   the first 3 s after detection and its median peak per loop-half afterwards, the largest rotor
   yaw moment, and the share of steps after detection in each saturation case of Fig 7.

After the first table, a line for each AFTC run that reaches the ground (none with the default
data): when, and how long after the fault.

    python docs/aftc_breakdown.py                                  # about 30 s
    python docs/aftc_breakdown.py --set aircraft.motor_tau=0.02    # a variant (all runs)
    python docs/aftc_breakdown.py --prototype-rates                # findings.md's C_lr, C_np, C_nr
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from fmus.common.aero import DEFAULT_FILE, AeroData, resolve
from fmus.common.atmosphere import density
from orchestrator import simulate
from orchestrator.paper import fault_points
from orchestrator.summary import deviation_from_reference, loop_phase

POINTS = (("I", "bottom"), ("II", "ascending"), ("III", "top"), ("IV", "descending"))
# findings.md's prototype: the rate derivatives as constants at the traction trim (C_L about 1)
PROTOTYPE_RATES = {"Cl_r": 0.25, "Cn_p": -0.10, "Cn_r": -0.06}


def moment_terms(res: np.ndarray, sel: np.ndarray, aero: AeroData) -> dict[str, float]:
    """Mean roll and yaw moments (N m) over ``sel``: the beta, p and r terms of eq (9) and the
    surface and rotor moments the aircraft FMU reports."""
    acc = dict.fromkeys(("l_beta", "l_p", "l_r", "n_beta", "n_p", "n_r"), 0.0)
    S, B = aero.reference["S"], aero.reference["b"]  # checked against the airframe at start-up
    d = aero.derivative
    idx = np.flatnonzero(sel)
    for i in idx:
        va, alpha, beta = (float(res[f"aircraft.{k}"][i]) for k in ("airspeed", "alpha", "beta"))
        qsb = 0.5 * density(float(res["aircraft.altitude"][i])) * va * va * S * B
        p_hat = float(res["aircraft.p"][i]) * B / (2.0 * va)
        r_hat = float(res["aircraft.r"][i]) * B / (2.0 * va)
        acc["l_beta"] += qsb * d("Cl_beta", alpha) * beta
        acc["l_p"] += qsb * d("Cl_p", alpha) * p_hat
        acc["l_r"] += qsb * d("Cl_r", alpha) * r_hat
        acc["n_beta"] += qsb * d("Cn_beta", alpha) * beta
        acc["n_p"] += qsb * d("Cn_p", alpha) * p_hat
        acc["n_r"] += qsb * d("Cn_r", alpha) * r_hat
    out = {k: v / len(idx) for k, v in acc.items()}
    for axis, name in (("x", "l"), ("z", "n")):
        out[f"{name}_surfaces"] = float(res[f"aircraft.surface_moment_{axis}"][sel].mean())
        out[f"{name}_rotors"] = float(res[f"aircraft.rotor_moment_{axis}"][sel].mean())
    return out


def condition(res: np.ndarray, sel: np.ndarray, aero: AeroData) -> dict[str, float]:
    """Mean flight condition over ``sel``."""
    t = res["time"][sel]
    C = aero.reference["c"]
    lift = [aero.coefficients(a, 0.0, 0.0, q * C / (2.0 * v), 0.0, 0.0, de, 0.0)[2]
            for a, q, v, de in zip(res["aircraft.alpha"][sel], res["aircraft.q"][sel],
                                   res["aircraft.airspeed"][sel], res["aircraft.elevator"][sel],
                                   strict=True)]
    thrust = sum(res[f"aircraft.rotor_{k}_thrust"][sel] for k in range(1, 5))
    return {
        "airspeed": float(res["aircraft.airspeed"][sel].mean()),
        "alpha": math.degrees(float(res["aircraft.alpha"][sel].mean())),
        "beta": math.degrees(float(res["aircraft.beta"][sel].mean())),
        "CL": float(np.mean(lift)),
        "thrust": float(thrust.mean()),
        "force": float(res["tether.ground_force"][sel].mean()),
        "reel": float(res["winch.speed"][sel].mean()),
        "rate": float(np.polyfit(t, loop_phase(res)[sel], 1)[0]),
        "radius": float(res["controller.distance"][sel].mean()),
    }


def prototype_rates_file(folder: Path) -> str:
    """The default data with findings.md's constant C_lr, C_np, C_nr, written into ``folder``."""
    data = json.loads(resolve(DEFAULT_FILE).read_text())
    data["derivatives"].update(PROTOTYPE_RATES)
    data["description"] = "aero_default.json with the feasibility prototype's rate derivatives"
    path = folder / "aero_prototype_rates.json"
    path.write_text(json.dumps(data))
    return str(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], metavar="COMPONENT.PARAMETER=VALUE",
                        help="parameter override for every run, as for awes-cosim run")
    parser.add_argument("--prototype-rates", action="store_true",
                        help="fly findings.md's constant C_lr 0.25, C_np -0.10, C_nr -0.06 "
                             "instead of the derived ones that follow C_L")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        overrides = list(args.set)
        if args.prototype_rates:
            path = prototype_rates_file(Path(tmp))
            overrides += [f"aircraft.aero_data={path}", f"controller.aero_data={path}"]
        report(overrides)


def report(overrides: list[str]) -> None:
    """Run the study's no-failure run and AFTC runs and print the four tables."""
    common = {"stop_time": 70.0, "plots": False, "progress": False, "keep_files": False,
              "overrides": overrides}
    ref = simulate(fault="none", **common)
    aero = AeroData.load(ref.parameters["aircraft"]["aero_data"])
    period = float(ref.summary["loop_period_s"])
    times = fault_points(ref.results)
    runs = {p: simulate(fault_time=times[p], **common) for _, p in POINTS}

    print("| point | avg / max distance (m) | at the max: along the line of sight / across (m) "
          "| extra tether at the end (m) |")
    print("|---|---|---|---|")
    windows = {}
    for label, p in POINTS:
        r, tf = runs[p], times[p]
        dev = deviation_from_reference(r.results, ref.results, tf, period)
        k = int(np.argmax(dev["distance"]))
        t_end = float(dev["time"][-1])
        extra = float(np.interp(t_end, r.results["time"], r.results["tether.length"])
                      - np.interp(t_end, ref.results["time"], ref.results["tether.length"]))
        print(f"| {label} {p} | {dev['distance'].mean():.1f} / {dev['distance'].max():.1f} | "
              f"{dev['radial'][k]:.1f} / {dev['cross'][k]:.1f} | {extra:.1f} |")
        t_det = r.summary["fault_detected_time_s"]
        windows[p] = (t_det + 1.0, tf + period)
    for label, p in POINTS:  # none with the default data
        contact = runs[p].summary.get("ground_contact_time_s")
        if contact is not None:
            print(f"\npoint {label} {p}: the AFTC run reaches the ground at {contact:.2f} s, "
                  f"{contact - times[p]:.1f} s after the fault")

    print("\n| point | run | airspeed (m/s) | alpha (deg) | beta (deg) | C_L | rotor thrust (N) "
          "| ground tether force (N) | reel-out (m/s) | loop rate (rad/s) | radius (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for label, p in POINTS:
        lo, hi = windows[p]
        for name, r in (("no failure", ref), ("AFTC", runs[p])):
            t = r.results["time"]
            c = condition(r.results, (t >= lo) & (t <= hi), aero)
            print(f"| {label} | {name} | {c['airspeed']:.1f} | {c['alpha']:.1f} | "
                  f"{c['beta']:.1f} | {c['CL']:.2f} | {c['thrust']:.0f} | {c['force']:.0f} | "
                  f"{c['reel']:.2f} | {c['rate']:.3f} | {c['radius']:.1f} |")

    lo, hi = windows["bottom"]
    print(f"\nMoment balance at point I, mean over {lo:.1f}-{hi:.1f} s (N m)\n")
    print("| run | roll: C_lbeta beta | C_lp p | C_lr r | surfaces | rotors "
          "| yaw: C_nbeta beta | C_np p | C_nr r | surfaces | rotors |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in (("no failure", ref), ("AFTC", runs["bottom"])):
        t = r.results["time"]
        m = moment_terms(r.results, (t >= lo) & (t <= hi), aero)
        print(f"| {name} | " + " | ".join(f"{m[k]:.1f}" for k in (
            "l_beta", "l_p", "l_r", "l_surfaces", "l_rotors",
            "n_beta", "n_p", "n_r", "n_surfaces", "n_rotors")) + " |")

    print("\n| point | M_d,z max, first 3 s after detection (N m) | M_d,z peaks later, median "
          "(N m) | rotor yaw moment max (N m) | steps after detection in saturation case "
          "0 / 1 / 2 / 3 (%) |")
    print("|---|---|---|---|---|")
    for label, p in POINTS:
        res, t_det = runs[p].results, runs[p].summary["fault_detected_time_s"]
        t, mdz = res["time"], res["controller.desired_moment_z"]
        first = (t >= t_det) & (t <= t_det + 3.0)
        later = t > t_det + 3.0
        half = 0.5 * period  # one peak of |M_d,z| per half loop
        peaks = [float(np.abs(mdz[later & (t >= a) & (t < a + half)]).max())
                 for a in np.arange(t_det + 3.0, float(t[-1]) - half, half)]
        case = res["controller.saturation_case"][t >= t_det]
        shares = " / ".join(f"{100.0 * np.mean(np.rint(case) == k):.1f}" for k in range(4))
        later_peaks = f"{np.median(peaks):.1f}" if peaks else "- (run ended)"
        print(f"| {label} {p} | {np.abs(mdz[first]).max():.1f} | {later_peaks} | "
              f"{np.abs(res['aircraft.rotor_moment_z'][t >= t_det]).max():.1f} | {shares} |")


if __name__ == "__main__":
    from orchestrator.cli import exit_now

    main()
    exit_now(0)  # past the teardown, where pythonfmu now and then crashes (cli.exit_now)
