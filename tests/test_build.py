"""The build (orchestrator/build.py): what its caches and staleness check follow."""

from __future__ import annotations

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
