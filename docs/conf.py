"""Sphinx configuration of the lumptrack documentation (the API reference and the theory pages).

Sphinx rather than MkDocs: the docstrings already use Sphinx's roles (``:class:``,
``:func:``, ``:data:``, ``:meth:``) and Google sections, which autodoc + napoleon read as
they are, and ``-W`` makes every malformed docstring a build error the test suite sees.
myst-parser makes the Markdown pages of ``docs/`` part of the same site.
"""

from importlib.metadata import version as _version

project = "lumptrack"
author = "lumptrack developers"
copyright = "2026, lumptrack developers"
release = _version("lumptrack")
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

html_theme = "alabaster"
html_title = f"lumptrack {release}"

_HERE = __import__("pathlib").Path(__file__).resolve().parent
_THEORY_MARK = "% theory pages: filled in by conf.py"


def _theory_pages() -> list[str]:
    """Every Markdown page of ``docs/`` and ``docs/theory/`` but the index, as docnames."""
    pages = [p for p in (*_HERE.glob("*.md"), *_HERE.glob("theory/*.md")) if p.stem != "index"]
    return sorted(str(p.relative_to(_HERE).with_suffix("")) for p in pages)


def _fill_theory_toctree(app, docname, source):
    """List the theory pages in the index's toctree, so a page added appears by itself."""
    if docname == "index":
        source[0] = source[0].replace(_THEORY_MARK, "\n".join(_theory_pages()))


def _escape_bars(app, what, name, obj, options, lines):
    """Docstrings write norms as ``|x|`` (plain-text readable); reST reads a substitution."""
    for i, line in enumerate(lines):
        if "|" in line:
            parts = line.split("``")  # odd parts are literals: left as they are
            parts[::2] = [p.replace("|", r"\|") for p in parts[::2]]
            lines[i] = "``".join(parts)


def setup(app):
    app.connect("source-read", _fill_theory_toctree)
    app.connect("autodoc-process-docstring", _escape_bars)
