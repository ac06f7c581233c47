"""The results page says what `awes-cosim paper` wrote: docs/results.md against the table.csv
and errata.csv it wrote into docs/figures/ (tests/test_studies.py checks that a fresh run of the
study still writes those)."""

import csv
import math
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
POINTS = {"I": "bottom", "II": "ascending", "III": "top", "IV": "descending"}


def _csv(name: str) -> list[dict]:
    with (DOCS / "figures" / name).open() as f:
        return list(csv.DictReader(f))


def _by_point(name: str) -> dict[tuple[str, bool], dict]:
    return {(r["position"], r["aftc"] == "True"): r for r in _csv(name)}


def _page() -> str:
    return (DOCS / "results.md").read_text()


def _table(header_start: str) -> list[list[str]]:
    """The cells of the markdown table whose header row starts with ``header_start``."""
    lines = _page().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(header_start))
    rows = []
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip("|").split("|")])
    return rows


def _rows() -> dict[tuple[str, bool], dict]:
    return _by_point("table.csv")


def _pair(avg: str, mx: str) -> str:
    return f"{float(avg):.1f} / {float(mx):.1f}"


def test_the_fault_point_table_is_table_csv():
    """Each of the page's four fault-point rows: time, delay, distances with and without AFTC,
    the lowest altitude with AFTC and the ground contact without, to the printed digits."""
    rows = _rows()
    cells = _table("| point | fault (s)")
    assert [c[0].split()[1] for c in cells] == list(POINTS.values())
    for c in cells:
        on, off = rows[c[0].split()[1], True], rows[c[0].split()[1], False]
        assert c[1] == f"{float(on['fault_time_s']):.2f}" == f"{float(off['fault_time_s']):.2f}"
        assert c[2] == f"{float(on['detection_delay_s']):.2f}"
        assert c[3] == _pair(on["avg_distance_m"], on["max_distance_m"])
        assert c[4] == _pair(off["avg_distance_m"], off["max_distance_m"])
        assert c[5] == f"{float(on['min_altitude_m']):.1f}"
        contact = off["ground_contact_time_s"]
        assert c[6] == (f"{float(contact):.2f} s" if contact else
                        f"none before 70 s (lowest {float(off['min_altitude_m']):.1f} m)")


def test_the_fault_times_and_the_claims_table_are_table_csv():
    """The bold fault times of the text and the ranges beside the paper's claims."""
    rows = _rows()
    times = [f"{float(rows[p, True]['fault_time_s']):.2f} s ({n}, {p})"
             for n, p in POINTS.items()]
    assert f"**{', '.join(times)}**" in " ".join(_page().split())

    def span(aftc: bool, key: str, mean: bool) -> str:
        v = [float(r[key]) for (_, a), r in rows.items() if a is aftc]
        digits = 0 if not aftc and key == "max_distance_m" else 1
        text = f"{min(v):.{digits}f}-{max(v):.{digits}f} m"
        return text + (f" (mean {sum(v) / len(v):.{0 if not aftc else 1}f} m)" if mean else "")

    claims = {c[0]: c[2] for c in _table("| | paper | this co-simulation")}
    assert claims["with AFTC, average distance"] == span(True, "avg_distance_m", True)
    assert claims["with AFTC, maximum distance"] == span(True, "max_distance_m", False)
    v = [float(r["avg_distance_m"]) for (_, a), r in rows.items() if not a]
    assert claims["without AFTC, average distance"] == (
        f"{min(v):.0f}-{max(v):.0f} m (mean {sum(v) / len(v):.0f} m)")
    assert claims["without AFTC, maximum distance"] == span(False, "max_distance_m", False)
    delays = [float(r["detection_delay_s"]) for r in rows.values()]
    assert claims["fault detected"] == f"always, {min(delays):.2f}-{max(delays):.2f} s"


@pytest.mark.parametrize("name", ["offset_saturation", "elevator_at_trim", "literal_allocation",
                                  "table3_gains"])
def test_the_errata_table_is_errata_csv(name):
    """A variant's AFTC distances on the page, at the four points, are errata.csv's."""
    row = next(r for r in _csv("errata.csv") if r["variant"] == name)
    printed = ", ".join(_pair(row[f"{p}_avg_m"], row[f"{p}_max_m"]) for p in POINTS.values())
    lines = [ln for ln in _page().splitlines() if ln.startswith("| ")]
    keys = {"offset_saturation": "saturation_mode=offset",
            "elevator_at_trim": "zero_elevator_on_recovery=false",
            "literal_allocation": "literal_allocation=true", "table3_gains": "Table 3's K_c"}
    line = next(ln for ln in lines if keys[name] in ln)
    assert line.rstrip(" |").endswith(printed.replace(" / ", "/")), line


def test_the_project_row_and_the_false_alarms_of_the_errata_table():
    """The project row is table.csv's AFTC distances; the variants with a false alarm in their
    no-failure run say when."""
    rows = _rows()
    printed = ", ".join(_pair(rows[p, True]["avg_distance_m"], rows[p, True]["max_distance_m"])
                        for p in POINTS.values()).replace(" / ", "/")
    page = _page()
    assert re.search(rf"\| project \(consistent equations\) \| flies, no flag \| "
                     rf"{re.escape(printed)} \|", page)
    for row in _csv("errata.csv"):
        if row["no_fault_false_alarm_time_s"]:
            t = float(row["no_fault_false_alarm_time_s"])
            assert f"false alarm at {t:.1f} s" in page, row["variant"]


def test_the_body_axis_table_is_its_table_csv():
    """The section on the known error in the aerodynamic data prints the study run with the
    body-axis set (docs/figures/body_axes/table.csv), and its errata figures."""
    rows = _by_point("body_axes/table.csv")
    cells = _table("| point (body-axis data) | fault (s)")
    assert len(cells) == 4
    for c in cells:
        on, off = rows[c[0].split()[1], True], rows[c[0].split()[1], False]
        assert c[1:] == [f"{float(on['fault_time_s']):.2f}",
                         f"{float(on['detection_delay_s']):.2f}",
                         _pair(on["avg_distance_m"], on["max_distance_m"]),
                         _pair(off["avg_distance_m"], off["max_distance_m"]),
                         f"{float(on['min_altitude_m']):.1f}"]
    page = " ".join(_page().split())
    for row in _csv("body_axes/errata.csv"):
        if row["variant"] in ("offset_saturation", "elevator_at_trim", "table3_gains"):
            printed = ", ".join(_pair(row[f"{p}_avg_m"], row[f"{p}_max_m"])
                                for p in POINTS.values()).replace(" / ", "/")
            assert printed in page, row["variant"]


def test_the_yaw_loop_margins_of_tuning_md(doc_script):
    """docs/tuning_study.py --yaw-loop: without servo and delay the loop K_r N_dr/(J s - N_r)
    is first order, so its phase margin lies between 90 and 180 deg; a pure delay keeps the
    crossover and takes 1.5 T w_c off the margin; and the crossovers and margins tuning.md
    quotes are what the function gives."""
    from fmus.common.aero import AeroData

    study = doc_script("tuning_study")
    aero = AeroData.load("aero_body_axes.json")
    wc, pm = study.yaw_loop(-0.6, aero, servo_tau=0.0, period=0.0)
    assert 90.0 < pm < 180.0 and wc > 10.0
    wc_delayed, pm_delayed = study.yaw_loop(-0.6, aero, servo_tau=0.0, period=0.01)
    assert wc_delayed == wc
    assert pm - pm_delayed == pytest.approx(math.degrees(0.015 * wc), abs=0.05)
    loops = [study.yaw_loop(k_r, aero) for k_r in (-0.6, -0.75, -0.9, -1.2)]
    margins = [m for _, m in loops]
    assert margins == sorted(margins, reverse=True)  # a larger |K_r| rings more
    page = (DOCS / "tuning.md").read_text()
    for k_r, (w, m) in zip(("-0.6 (Table 3)", "-0.75", "-0.9", "-1.2"), loops, strict=True):
        assert f"| {k_r} | {w:.1f} | {m:.0f} |" in page, k_r
