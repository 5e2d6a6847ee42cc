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
    # every page of the user guide is reached from its index, also those listed by no name
    guide = (tmp_path / "html" / "guide" / "index.html").read_text()
    for page in (DOCS / "guide").glob("*.md"):
        if page.stem != "index":
            assert f'href="{page.stem}.html"' in guide, page.stem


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


ROOT = DOCS.parent
README = ROOT / "README.md"


def test_the_readme_is_a_landing_page_whose_links_exist():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    # the two set-up commands, exactly as CI and new users run them
    assert (
        '```bash\npython3 -m venv .venv && . .venv/bin/activate && pip install -e ".[all]" '
        "&& lumptrack paper\npython -m pytest -q\n```"
    ) in text
    assert "python -m pytest -q" in (ROOT / ".ci" / "run").read_text()
    import re

    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert any(link.startswith("docs/guide/") for link in links)
    for link in links:
        assert (ROOT / link).exists(), link


def test_the_readme_first_result_runs(capsys):
    import re

    block = re.search(r"## A first result\n\n```python\n(.*?)```", README.read_text(), re.S)
    assert block is not None and len(block.group(1).strip().splitlines()) <= 6
    exec(compile(block.group(1), "README.md", "exec"), {})
    error = float(capsys.readouterr().out.strip())
    assert 1e-3 < error < 3e-3  # [m]: the README says about 2 mm
