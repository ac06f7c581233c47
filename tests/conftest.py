"""Shared fixtures: rotor tables and built FMUs, made once per test session."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from fmus.common.rotor import RotorTables, TableGrid
from orchestrator import build


@pytest.fixture(scope="session")
def doc_script():
    """Load a script of docs/ as a module: ``doc_script("tuning_study")``."""
    import importlib.util

    def load(name: str):
        spec = importlib.util.spec_from_file_location(
            name, Path(__file__).resolve().parents[1] / "docs" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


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


@pytest.fixture
def edited_fmu(built, tmp_path):
    """A built FMU with one attribute of its model description changed, as an FMU of another
    tool may declare it: ``edited_fmu("winch", b'canGetAndSetFMUstate="true"', b'..."false"')``
    gives the path of the copy."""
    import zipfile

    def edit(name: str, old: bytes, new: bytes) -> Path:
        path = tmp_path / f"{name}-edited.fmu"
        with zipfile.ZipFile(built[f"fmu:{name}"]) as src, zipfile.ZipFile(path, "w") as dst:
            for item in src.infolist():
                data = src.read(item)
                if item.filename == "modelDescription.xml":
                    assert old in data
                    data = data.replace(old, new)
                dst.writestr(item, data)
        return path

    return edit


def edited_sources(folder: Path, file: str, old: str, new: str) -> Path:
    """A copy of fmus/ in ``folder`` with ``old`` in ``file`` (relative to fmus/) replaced by
    ``new``: the source of a variant FMU."""
    import shutil

    source = folder / "fmus"
    shutil.copytree(build.FMU_SOURCE, source, ignore=shutil.ignore_patterns("__pycache__"))
    path = source / file
    text = path.read_text()
    assert old in text, f"{file} no longer has {old!r}"
    path.write_text(text.replace(old, new))
    return source


@pytest.fixture(scope="session")
def ideal_winch(built, tmp_path_factory) -> Path:
    """A winch FMU built from modified code: an ideal winch whose reel-out speed equals its
    reference at the end of every step (tau_w shrunk a billion-fold inside the model)."""
    tmp = tmp_path_factory.mktemp("ideal_winch")
    source = edited_sources(tmp, "winch/model.py", "    decay = math.exp(-h / tau)",
                            "    tau = 1e-9 * tau\n    decay = math.exp(-h / tau)")
    spec = next(s for s in build.FMUS if s.name == "winch")
    return build.build_fmu(spec, tmp / "out", source=source)


_SESSION: dict[str, int] = {}


def pytest_sessionfinish(session, exitstatus) -> None:
    _SESSION["exitstatus"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config) -> None:
    """A pytest process ends as the awes-cosim command does (orchestrator.cli.exit_now): the
    FMUs it loaded, through pythonfmu, can corrupt the heap in the interpreter's teardown and
    turn a passed run into exit code 134. Not when pytest runs inside another program."""
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path()
    ours = script.name in ("pytest", "py.test") or script.parts[-2:] == ("pytest", "__main__.py")
    if ours and "exitstatus" in _SESSION and not os.environ.get("AWES_COSIM_FULL_TEARDOWN"):
        from orchestrator.cli import exit_now

        exit_now(_SESSION["exitstatus"])
