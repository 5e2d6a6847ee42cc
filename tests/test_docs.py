"""The API reference builds from the docstrings with every Sphinx warning an error."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _sphinx(source: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", *extra,
         str(source), str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


@pytest.mark.slow
def test_the_docs_build_with_warnings_as_errors(tmp_path):
    build = _sphinx(DOCS, tmp_path / "html")
    assert build.returncode == 0, build.stderr
    api = (tmp_path / "html" / "api" / "lumptrack.html").read_text()
    for name in ("RobustTrackingController", "simulate", "SimulationResult.to_xarray"):
        assert name in api, name
    assert "joint_tracking" in (tmp_path / "html" / "api" / "plot.html").read_text()
    assert "API reference" in (tmp_path / "html" / "index.html").read_text()


def test_a_broken_docstring_fails_the_build(tmp_path):
    (tmp_path / "broken_module.py").write_text(
        textwrap.dedent('''
            """A module."""

            def f(x):
                """Do something.

                Args:
                    x: A value
                        with a bad indent
                      that reST cannot read.

                ``unclosed literal
                """
            ''')
    )
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "conf.py").write_text(
        f"import sys\nsys.path.insert(0, {str(tmp_path)!r})\n"
        "extensions = ['sphinx.ext.autodoc', 'sphinx.ext.napoleon']\n"
    )
    (tmp_path / "src" / "index.rst").write_text(
        "Test\n====\n\n.. automodule:: broken_module\n   :members:\n"
    )
    build = _sphinx(tmp_path / "src", tmp_path / "html")
    assert build.returncode != 0 and "broken_module" in build.stderr
