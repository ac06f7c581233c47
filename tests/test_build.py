"""The build (orchestrator/build.py): its caches, its staleness check, builds at once."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import uuid
import zipfile

import fmpy
import numpy as np
import pytest
from conftest import edited_sources
from fmpy.validation import validate_fmu

from orchestrator import __version__, build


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


def test_the_rotor_table_cache_follows_numpy(monkeypatch):
    """The rotor tables are solved by numpy: another numpy version gets a cache key, hence
    tables, of its own."""
    key = build.rotor_table_key()
    monkeypatch.setattr(np, "__version__", "1.0.0")
    assert build.rotor_table_key() != key


def test_tables_solved_for_new_code_replace_the_older_ones(tmp_path, monkeypatch):
    """The cache holds the default parameters' tables of the current solver code only: tables
    solved for a new key remove those of other keys (19 MB each, one per solver edit), and a
    cache already holding the current key is left alone."""
    import fmus.common.rotor as rotor

    class Tables:
        def save(self, path):
            path.write_bytes(b"tables")

    monkeypatch.setattr(rotor, "build_tables", lambda params: Tables())
    cache = tmp_path / "cache"
    cache.mkdir()
    old = cache / "rotor_tables_0123456789ab.npz"
    old.write_bytes(b"old")
    other = cache / "notes.txt"
    other.write_text("kept")
    path = build.rotor_table_file(cache)
    assert path.read_bytes() == b"tables"
    assert sorted(p.name for p in cache.iterdir()) == sorted([path.name, "notes.txt"])
    old.write_bytes(b"old")  # the current key's file exists: nothing is solved or removed
    assert build.rotor_table_file(cache) == path and old.exists()


def test_the_staleness_check_follows_contents_files_and_pythonfmu(built, tmp_path):
    """The build is up to date after it is made and while its inputs keep their contents
    (whatever their mtimes); a changed, removed or added input, a module the builder imports
    (ssp.py, __init__.py with the version), another pythonfmu or numpy (which solves the rotor
    tables) or a missing output make it stale, each with its reason. A module the builder does
    not run changes nothing."""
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
    (folder / build.MANIFEST).write_text(json.dumps({**recorded, "numpy": "1.0.0"}))
    assert build.staleness(folder, root).startswith("built with numpy 1.0.0")  # the tables'
    old = {k: v for k, v in recorded.items() if k != "numpy"}  # a manifest of before numpy
    (folder / build.MANIFEST).write_text(json.dumps(old))
    assert build.staleness(folder, root).startswith("built with numpy None")
    (folder / build.MANIFEST).write_text(json.dumps(recorded))
    (folder / "ssp" / "no_aftc.ssp").unlink()
    assert build.staleness(folder, root) == f"{folder / 'ssp' / 'no_aftc.ssp'} missing"
    for broken in ("{", "[]", json.dumps({**recorded, "files": []})):
        (folder / build.MANIFEST).write_text(broken)
        assert build.staleness(folder, root) == f"no complete build in {folder}"
    (folder / build.MANIFEST).unlink()
    assert build.staleness(folder, root) == f"no complete build in {folder}"


def _sound_fmu(data: bytes, label: str, tmp_path) -> None:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert zf.testzip() is None, label
    path = tmp_path / "checked.fmu"
    path.write_bytes(data)
    assert validate_fmu(str(path)) == [], label


def test_two_builds_into_one_folder_at_once_both_succeed_with_sound_archives(tmp_path):
    """Two `awes-cosim build --out DIR` started together: the second waits for the first's
    lock and then finds the folder up to date; both exit 0, and every FMU and archive, the
    FMUs inside the archives too, is a sound zip that fmpy validates."""
    out = tmp_path / "build"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(build.REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    command = [sys.executable, "-m", "orchestrator.cli", "build", "--out", str(out)]
    procs = [subprocess.Popen(command, cwd=tmp_path, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    results = [p.communicate(timeout=900) for p in procs]
    for p, (stdout, stderr) in zip(procs, results, strict=True):
        assert p.returncode == 0, stdout + stderr
        assert stdout.split() == [str(x) for x in [*build.build_outputs(out)["fmus"],
                                                   *build.build_outputs(out)["ssp"]]]
    waited = [stderr for _, stderr in results if "up to date" in stderr]
    assert len(waited) == 1, results  # one built, the other found its build
    assert "waiting for the build running in" in waited[0]
    assert build.staleness(out) == ""
    assert sorted(p.name for p in out.rglob("*") if ".tmp" in p.name) == []
    for fmu in build.build_outputs(out)["fmus"]:
        _sound_fmu(fmu.read_bytes(), str(fmu), tmp_path)
    for archive in build.build_outputs(out)["ssp"]:
        with zipfile.ZipFile(archive) as zf:
            assert zf.testzip() is None, archive
            inner = [n for n in zf.namelist() if n.endswith(".fmu")]
            assert len(inner) == len(build.FMUS), archive
            for name in inner:
                _sound_fmu(zf.read(name), f"{archive}!{name}", tmp_path)


def test_an_up_to_date_folder_is_built_again_only_when_forced(tmp_path):
    """build_all on an up-to-date folder touches nothing; with force it replaces every output
    and removes the archive of an .ssd that is no longer in ssp/."""
    out = tmp_path / "build"
    assert build.build_all(out).reason == f"no complete build in {out}"
    outputs = [*build.build_outputs(out)["fmus"], *build.build_outputs(out)["ssp"]]
    files = {p: p.stat().st_ino for p in outputs}
    again = build.build_all(out)
    assert again.reason == "" and [*again.fmus, *again.ssp] == outputs
    assert {p: p.stat().st_ino for p in outputs} == files
    gone = out / "ssp" / "renamed_since.ssp"
    gone.write_bytes(b"an archive of an .ssd removed from ssp/")
    assert build.build_all(out, force=True).reason == "forced"
    assert all(p.stat().st_ino != files[p] for p in outputs)
    assert sorted((out / "ssp").iterdir()) == build.build_outputs(out)["ssp"]
    assert build.staleness(out) == ""


def test_a_failed_pack_keeps_the_archive_it_would_replace(built, tmp_path, monkeypatch):
    """An .ssp is written to a temporary file and moved into place complete: packing that fails
    half-way (the disk full at the third FMU) leaves the previous archive as it was, and no
    temporary file."""
    dest = tmp_path / "out"
    fmus = built["fmu:winch"].parent
    ssd = build.SSP_SOURCE / "SystemStructure.ssd"
    packed = build.pack_ssp(ssd, fmus, dest)
    before = packed.read_bytes()
    write = zipfile.ZipFile.write
    written = []

    def full_disk(self, filename, arcname=None, *args, **kwargs):
        written.append(arcname)
        if len(written) == 4:  # the structure, then FMUs
            raise OSError(28, "No space left on device")
        return write(self, filename, arcname, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "write", full_disk)
    with pytest.raises(OSError, match="No space left"):
        build.pack_ssp(ssd, fmus, dest)
    assert packed.read_bytes() == before
    assert [p.name for p in dest.iterdir()] == [packed.name]


def test_a_rebuild_keeps_guid_and_version_and_changed_code_changes_them(built, ideal_winch,
                                                                         tmp_path):
    """Two builds of the same sources (and the project's build) describe the FMU with the same
    guid (a uuid5) and version (package version + the hash of what it bundles, as its entry
    module is named), without a generation time; a winch built from changed code has another
    guid and version. fmpy still finds no problem."""
    spec = next(s for s in build.FMUS if s.name == "winch")
    fmus = [build.build_fmu(spec, tmp_path / "a"), build.build_fmu(spec, tmp_path / "b"),
            built["fmu:winch"]]
    mds = [fmpy.read_model_description(str(p)) for p in fmus]
    assert len({md.guid for md in mds}) == 1 and len({md.version for md in mds}) == 1
    with zipfile.ZipFile(fmus[0]) as zf:
        entry = zf.read("resources/slavemodule.txt").decode()
        page = zf.read("documentation/index.html").decode()
    assert entry.startswith("winch_")
    assert mds[0].version == f"{__version__}+{entry.removeprefix('winch_')}"
    assert f"FMU of awes-cosim {mds[0].version}," in page
    assert str(uuid.UUID(mds[0].guid)) == mds[0].guid
    assert mds[0].generationDateAndTime is None
    assert validate_fmu(str(fmus[0])) == []
    variant = fmpy.read_model_description(str(ideal_winch))
    assert variant.guid != mds[0].guid and variant.version != mds[0].version


def test_the_guid_follows_the_builder_and_pythonfmu(tmp_path, monkeypatch):
    """The same bundled sources (the same entry module and version) built by other builder
    code (which writes the entry module and the FMU around it) or packed by another pythonfmu
    give another guid."""
    import pythonfmu

    version, guid = build._identity("winch_0123456789", "0123456789")
    edited = tmp_path / "build.py"
    shutil.copyfile(build.__file__, edited)
    _append(edited)
    with monkeypatch.context() as m:
        m.setattr(build, "__file__", str(edited))
        assert build._identity("winch_0123456789", "0123456789")[0] == version
        assert build._identity("winch_0123456789", "0123456789")[1] != guid
    assert build._identity("winch_0123456789", "0123456789") == (version, guid)
    monkeypatch.setattr(pythonfmu, "__version__", "0.6.2")
    assert build._identity("winch_0123456789", "0123456789")[1] != guid


def test_a_build_cut_off_leaves_its_folder_stale(tmp_path, monkeypatch):
    """A build that fails half-way (the disk full after the first FMU built from edited
    sources) leaves no manifest: its folder stays stale, also once the edit is undone and the
    sources are those its earlier build recorded again."""
    out = tmp_path / "build"
    for paths in build.build_outputs(out).values():
        for p in paths:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.touch()
    recorded = build.manifest()
    (out / build.MANIFEST).write_text(json.dumps(recorded))
    assert build.staleness(out) == ""
    edited = {**recorded, "files": {**recorded["files"], "fmus/winch/model.py": "0" * 64}}

    def cut_off(dest):
        (dest / "winch.fmu").write_bytes(b"built from the edited winch")
        raise OSError(28, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(build, "manifest", lambda root=build.REPO: edited)
        m.setattr(build, "build_fmus", cut_off)
        with pytest.raises(OSError, match="No space left"):
            build.build_all(out)
    assert build.staleness(out) == f"no complete build in {out}"


def test_a_variant_package_gets_the_rotor_tables_its_own_code_solves(tmp_path):
    """build_fmu from another ``fmus`` package solves the rotor tables with that package's
    rotor.py (here: a coarser altitude grid), not with this one's."""
    source = edited_sources(tmp_path, "common/rotor.py",
                            "    h: tuple[float, ...] = (0.0, 500.0, 1000.0)",
                            "    h: tuple[float, ...] = (0.0, 1000.0)")
    spec = next(s for s in build.FMUS if s.name == "controller")
    fmu = build.build_fmu(spec, tmp_path / "out", tmp_path / "cache", source=source)
    with zipfile.ZipFile(fmu) as zf:
        data = zf.read(next(n for n in zf.namelist() if n.endswith("rotor_tables.npz")))
    with np.load(io.BytesIO(data)) as tables:
        assert tables["axis_h"].tolist() == [0.0, 1000.0]
        assert tables["thrust"].shape[-1] == 2
