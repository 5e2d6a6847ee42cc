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
    _check_math_renders_offline(tmp_path / "html")
    _check_every_public_name_is_documented(tmp_path / "html")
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
        "&& lumptrack paper\npython -m pytest -q -n 2\n```"
    ) in text
    assert "\npython -m pytest -q -n 2\n" in (ROOT / ".ci" / "run").read_text()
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
    assert 1e-4 < error < 4e-4  # [m]: the README says about 0.2 mm (the tuned scenario)


def _check_math_renders_offline(html: Path) -> None:
    """The theory pages carry math elements and load MathJax from the site, never a CDN."""
    import re

    for page in html.rglob("*.html"):
        text = page.read_text()
        for src in re.findall(r'<script[^>]*src="([^"]+)"', text):
            assert "://" not in src, (page, src)  # only the site's own files
        assert not re.search(r"cdn\.|jsdelivr|unpkg|cdnjs", text), page
    model = (html / "theory" / "model.html").read_text()
    assert model.count('class="math') >= 3
    assert 'src="../_static/mathjax/tex-chtml.js"' in model
    assert (html / "_static" / "mathjax" / "tex-chtml.js").stat().st_size > 100_000
    assert r"\ddot q" in model  # the TeX source that MathJax renders


def _check_every_public_name_is_documented(html: Path) -> None:
    """Each public name of each public module is in the reference (its module or lumptrack)."""
    import importlib
    import pkgutil

    from sphinx.util.inventory import InventoryFile

    import lumptrack

    sys.path.insert(0, str(DOCS))
    try:
        from conf import public_names
    finally:
        sys.path.remove(str(DOCS))
    with open(html / "objects.inv", "rb") as stream:
        inventory = InventoryFile.load(stream, "", lambda base, uri: uri)
    documented = {name for kind in inventory.values() for name in kind}
    by_name: dict[str, list[str]] = {}
    for full in documented:
        by_name.setdefault(full.rpartition(".")[2], []).append(full)
    missing = []
    for info in pkgutil.walk_packages(lumptrack.__path__, "lumptrack."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        module = importlib.import_module(info.name)
        for name in public_names(module):
            if f"{info.name}.{name}" in documented or f"lumptrack.{name}" in documented:
                continue
            # imported from another module: documented there, as the same object
            if not any(_is_the_same(full, getattr(module, name)) for full in by_name[name]):
                missing.append(f"{info.name}.{name}")
    for name in lumptrack.__all__:
        home = f"{getattr(getattr(lumptrack, name), '__module__', 'lumptrack')}.{name}"
        assert f"lumptrack.{name}" in documented or home in documented, name
    assert not missing, missing


def _is_the_same(full_name: str, obj) -> bool:
    import importlib

    module, _, name = full_name.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name) is obj
    except (ImportError, AttributeError):
        return False
