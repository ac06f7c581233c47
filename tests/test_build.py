"""The build (orchestrator/build.py): what its caches and staleness check follow."""

from __future__ import annotations

import json
import os
import shutil

from orchestrator import build


def _copy_sources(tmp_path):
    source = tmp_path / "fmus"
    shutil.copytree(build.FMU_SOURCE, source, ignore=shutil.ignore_patterns("__pycache__"))
    return source


def _append(path, text="\n# edited\n"):
    path.write_text(path.read_text() + text)


def test_the_rotor_table_cache_follows_the_code_that_solves_the_tables(tmp_path, rotor_tables):
    """The cache key changes with rotor.py and with atmosphere.py, which rotor.py imports
    inside build_tables, and not with code the tables do not depend on."""
    source = _copy_sources(tmp_path)
    key = build.rotor_table_key(source)
    assert key == build.rotor_table_key()  # a copy of the same code: the same tables
    assert build.rotor_table_file(build.BUILD_DIR / "cache").name == f"rotor_tables_{key}.npz"
    _append(source / "winch" / "model.py")
    assert build.rotor_table_key(source) == key
    _append(source / "common" / "atmosphere.py")
    after_atmosphere = build.rotor_table_key(source)
    assert after_atmosphere != key
    _append(source / "common" / "rotor.py")
    assert build.rotor_table_key(source) not in (key, after_atmosphere)


def test_the_staleness_check_follows_contents_files_and_pythonfmu(built, tmp_path):
    """The build is up to date after it is made and while its inputs keep their contents
    (whatever their mtimes); a changed, removed or added input, a module the builder imports
    (ssp.py, __init__.py with the version), another pythonfmu or a missing output make it
    stale, each with its reason. A module the builder does not run changes nothing."""
    assert build.staleness(build.BUILD_DIR) == ""
    root = tmp_path / "project"
    for part in ("fmus", "ssp", "orchestrator"):
        shutil.copytree(build.REPO / part, root / part,
                        ignore=shutil.ignore_patterns("__pycache__"))
    folder = tmp_path / "build"
    for paths in build.build_outputs(folder, root).values():
        for p in paths:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.touch()
    recorded = json.loads((build.BUILD_DIR / build.MANIFEST).read_text())
    (folder / build.MANIFEST).write_text(json.dumps(recorded))
    assert build.staleness(folder, root) == ""
    for p in root.rglob("*"):
        os.utime(p, (1e9, 1e9))  # as a checkout may leave them
    assert build.staleness(folder, root) == ""

    def stale_after(change, path, reason):
        original = path.read_bytes()
        change(path)
        assert build.staleness(folder, root) == reason
        path.write_bytes(original)
        assert build.staleness(folder, root) == ""

    for name in ("orchestrator/ssp.py", "orchestrator/master.py", "orchestrator/__init__.py",
                 "orchestrator/build.py", "fmus/winch/model.py", "ssp/parameters/winch.ssv"):
        stale_after(_append, root / name, f"{name} changed")
    removed = "fmus/tether/tether.md"
    stale_after(lambda p: p.unlink(), root / removed, f"{removed} removed")
    (root / "ssp" / "notes.txt").write_text("x")
    assert build.staleness(folder, root) == "ssp/notes.txt added"
    (root / "ssp" / "notes.txt").unlink()
    _append(root / "orchestrator" / "cli.py")  # not run by the build
    assert build.staleness(folder, root) == ""

    (folder / build.MANIFEST).write_text(json.dumps({**recorded, "pythonfmu": "0.6.2"}))
    assert build.staleness(folder, root).startswith("built with pythonfmu 0.6.2")
    (folder / build.MANIFEST).write_text(json.dumps(recorded))
    (folder / "ssp" / "no_aftc.ssp").unlink()
    assert build.staleness(folder, root) == f"{folder / 'ssp' / 'no_aftc.ssp'} missing"
    for broken in ("{", "[]", json.dumps({**recorded, "files": []})):
        (folder / build.MANIFEST).write_text(broken)
        assert build.staleness(folder, root) == f"no complete build in {folder}"
    (folder / build.MANIFEST).unlink()
    assert build.staleness(folder, root) == f"no complete build in {folder}"
