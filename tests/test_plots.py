"""The plots of one run, on a synthetic result table (no FMUs): every file is written, the
altitude plot shows h_min itself, and the rotor moving mean is a mean."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from orchestrator import plots

COLUMNS = (["time", "aircraft.x", "aircraft.y", "aircraft.z", "controller.rudder_cmd",
            "aircraft.rudder", "tether.ground_force", "tether.aircraft_force", "winch.speed",
            "controller.reel_speed_ref", "controller.residual_norm",
            "controller.residual_filtered"]
           + [f"aircraft.rotor_{i}_speed" for i in range(1, 5)]
           + [f"tether.node_{k}_{a}" for k in range(1, 11) for a in "xyz"])


def _results(spin: bool) -> np.ndarray:
    t = np.arange(0.0, 10.0, 0.01)
    res = np.zeros(len(t), dtype=[(c, float) for c in COLUMNS])
    res["time"] = t
    res["aircraft.x"], res["aircraft.y"] = 200.0, 60.0 * np.sin(0.5 * t)
    res["aircraft.z"] = -(110.0 + 60.0 * np.cos(0.5 * t))
    for k in range(1, 11):
        for a in "xyz":
            res[f"tether.node_{k}_{a}"] = res[f"aircraft.{a}"] * k / 11.0
    if spin:
        for i in range(1, 5):
            res[f"aircraft.rotor_{i}_speed"] = np.where(t > 6.5, 300.0 + 200.0 * (i > 2), 0.0)
    return res


@pytest.mark.parametrize("fault, spin", [(None, False), (6.0, False), (6.0, True)])
def test_plot_run_writes_every_figure(tmp_path: Path, monkeypatch, fault, spin) -> None:
    summary = {"h_min_m": 50.0, "force_setpoint_N": 700.0,
               "fault": {"time_s": fault} if fault else None,
               "fault_detected_time_s": 6.5 if fault else None}
    labels: list[str] = []
    save = plt.Figure.savefig

    def spy(fig, path, **kw):
        labels.extend(t.get_text() for ax in fig.axes if ax.get_legend()
                      for t in ax.get_legend().get_texts())
        return save(fig, path, **kw)

    monkeypatch.setattr(plt.Figure, "savefig", spy)
    paths = plots.plot_run(_results(spin), summary, tmp_path)
    assert [p.name for p in paths] == [f"{n}.png" for n in (
        "trajectory", "altitude", "rudder", "tether_force", "reel_out_speed", "residual",
        "rotor_speeds")]
    assert all(p.stat().st_size > 0 for p in paths)
    assert "h_min (traction frame)" in labels
    assert any(s.startswith("tether at t =") for s in labels)
    assert (sum(s.startswith("fault (") for s in labels) > 0) == bool(fault)


def test_moving_mean() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    y = np.where(np.arange(len(t)) % 2 == 0, 1000.0, 5000.0)
    mean = plots._moving_mean(t, y, 0.5)
    assert mean.shape == y.shape
    assert np.allclose(mean[30:-30], 3000.0, atol=50.0)
