"""Packaging and the command line's manners: licence in the wheel, one version, help."""

import argparse
import shutil
import subprocess
import sys
import zipfile
from importlib.metadata import version
from pathlib import Path

import pytest

import lumptrack
from lumptrack.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def test_version_comes_from_the_package_metadata(capsys):
    assert lumptrack.__version__ == version("lumptrack")
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"lumptrack {version('lumptrack')}"
    assert "0.1.0" not in (ROOT / "src" / "lumptrack" / "__init__.py").read_text()


def test_bare_lumptrack_prints_the_help_and_succeeds(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: lumptrack")
    for command in ("paper", "demo", "plot", "snapshot"):
        assert command in out


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no subcommands")


def test_every_option_with_a_default_shows_it_and_every_command_has_a_description():
    for name, sub in _subparsers(build_parser()).items():
        assert sub.description and len(sub.description) > 40, name
        text = sub.format_help()
        for action in sub._actions:
            if action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
                assert f"(default: {action.default})" in " ".join(text.split()), (
                    name,
                    action.dest,
                )


def test_changelog_and_license_are_there():
    assert "BSD 3-Clause" in (ROOT / "LICENSE").read_text()
    assert "lumptrack developers" in (ROOT / "LICENSE").read_text()
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## {version('lumptrack')}" in changelog


def test_the_classifiers_are_pypis_and_declare_the_platform():
    import tomllib

    from trove_classifiers import classifiers as known

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    unknown = [c for c in project["classifiers"] if c not in known]
    assert unknown == [], unknown  # PyPI refuses an upload with any of these
    assert "Operating System :: POSIX :: Linux" in project["classifiers"]
    assert not any(c.startswith("Operating System :: Microsoft") for c in project["classifiers"])
    assert any(d.startswith("trimesh") for d in project["dependencies"])  # imported directly
    assert "urls" not in project  # no public address to give (getting-started says so)


@pytest.mark.slow
def test_the_wheel_and_the_sdist_carry_the_license(tmp_path):
    source = tmp_path / "source"
    tracked = _tracked_files()
    for name in tracked:  # a fresh checkout: the tracked files, nothing built or cached
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, source / name)
    build = subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--wheel", "--sdist",
         "--outdir", str(tmp_path / "dist"), str(source)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        licenses = [n for n in names if n.endswith("licenses/LICENSE")]
        assert licenses, names
        assert "BSD 3-Clause" in archive.read(licenses[0]).decode()
        metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
        text = archive.read(metadata).decode()
        assert "License-Expression: BSD-3-Clause" in text and "License-File: LICENSE" in text
        assert f"Version: {version('lumptrack')}" in text
        assert "lumptrack/sim/_native_aba.cpp" in names  # the native dynamics' source
    (sdist,) = (tmp_path / "dist").glob("*.tar.gz")
    import tarfile

    with tarfile.open(sdist) as archive:
        assert any(n.endswith("/LICENSE") for n in archive.getnames())
        inside = {n.split("/", 1)[1] for n in archive.getnames() if "/" in n}
    # the tests and every file they read travel with the sdist
    for name in tracked:
        if name.startswith(("tests/", "urdf/", "docs/", "benchmarks/", "examples/", "src/")):
            assert name in inside, name
    assert "classifier: operating system :: posix :: linux" in text.lower()
    assert "Requires-Dist: trimesh" in text
    assert not any("__pycache__" in n for n in inside)


def _tracked_files() -> list[str]:
    """The repository's tracked files (``git ls-files``), or the tree less caches without git."""
    try:
        listed = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=60
        ).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        listed = [
            str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
            if p.is_file() and not {"__pycache__", ".git", "venv", "_build"} & set(p.parts)
            and ".egg-info" not in str(p)
        ]  # fmt: skip
    return [name for name in listed if (ROOT / name).is_file()]
