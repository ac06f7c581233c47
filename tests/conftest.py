"""Shared fixtures: rotor tables and built FMUs, made once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from fmus.common.rotor import RotorParams, RotorTables, TableGrid, build_tables
from orchestrator import build


@pytest.fixture(scope="session")
def rotor_tables() -> RotorTables:
    """The default tables (solved once, cached like the build does)."""
    path = build.rotor_table_file(build.BUILD_DIR / "cache")
    tables = RotorTables.load(path)
    assert tables.grid == TableGrid()
    return tables


@pytest.fixture(scope="session")
def built() -> dict[str, Path]:
    """Every FMU and .ssp archive of the project, built into build/ if stale."""
    from orchestrator.simulation import RunOptions, resolve_structure

    resolve_structure(RunOptions())
    fmus = {p.stem: p for p in (build.BUILD_DIR / "fmus").glob("*.fmu")}
    ssps = {p.stem: p for p in (build.BUILD_DIR / "ssp").glob("*.ssp")}
    assert set(fmus) == {s.name for s in build.FMUS}
    return {**{f"fmu:{k}": v for k, v in fmus.items()}, **{f"ssp:{k}": v for k, v in ssps.items()}}


def fresh_tables(**grid) -> RotorTables:
    """Tables for a custom grid (for tests that need other ranges)."""
    return build_tables(RotorParams(), TableGrid(**grid))
