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
    "sphinx-mathjax-offline",
    "myst_parser",
]
# MathJax is served from the built site itself (sphinx-mathjax-offline copies its MathJax 3
# into _static/mathjax): the math renders offline, and no page loads a script from a CDN.
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_dmath_double_inline = True
myst_heading_anchors = 3

# The MuJoCo modules need the mujoco extra; without it autodoc documents them on a mock.
autodoc_mock_imports = [] if __import__("importlib.util").util.find_spec("mujoco") else ["mujoco"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

html_theme = "alabaster"
html_title = f"lumptrack {release}"

from pathlib import Path  # noqa: E402

_HERE = Path(__file__).resolve().parent
_PAGES_MARK = "% pages of "


def _pages(folder: str) -> list[str]:
    """Docnames of the Markdown pages in ``docs/<folder>`` (``.`` for docs/ itself)."""
    found = sorted((_HERE / folder).glob("*.md"))
    return [str(p.relative_to(_HERE).with_suffix("")) for p in found if p.stem != "index"]


def _fill_toctrees(app, docname, source):
    """Fill each ``% pages of <folder>`` line of an index with that folder's other pages.

    A page the guide, theory or design folders gain appears in the site by itself (after
    the pages a toctree lists by name, in the order it lists them), and an empty folder
    gives an empty table of contents rather than a warning. Names are relative to the
    index's own folder.
    """
    if docname != "index" and not docname.endswith("/index"):
        return
    here = docname.rpartition("/")[0]
    lines = source[0].splitlines()
    listed = {line.strip() for line in lines}
    out = []
    for line in lines:
        if line.startswith(_PAGES_MARK):
            folder = str(Path(here) / line.removeprefix(_PAGES_MARK).strip())
            for page in _pages(folder):
                name = str(Path(page).relative_to(here)) if here else page
                if name not in listed:
                    out.append(name)
        else:
            out.append(line)
    source[0] = "\n".join(out) + "\n"


def _escape_bars(app, what, name, obj, options, lines):
    """Docstrings write norms as ``|x|`` (plain-text readable); reST reads a substitution."""
    for i, line in enumerate(lines):
        if "|" in line:
            parts = line.split("``")  # odd parts are literals: left as they are
            parts[::2] = [p.replace("|", r"\|") for p in parts[::2]]
            lines[i] = "``".join(parts)


_PUBLIC_MODULE = ".. public-module:: "


def public_names(module) -> list[str]:
    """The public names of a module.

    Its ``__all__``, else the classes and functions it defines whose name does not start
    with an underscore (the API pages document these; ``tests/test_docs.py`` checks that
    each one is in the built reference).
    """
    import inspect

    if hasattr(module, "__all__"):
        return list(module.__all__)
    return [
        name for name, obj in vars(module).items()
        if not name.startswith("_") and (inspect.isclass(obj) or inspect.isfunction(obj))
        and getattr(obj, "__module__", None) == module.__name__
    ]  # fmt: skip


def _public_modules(app, docname, source):
    """Expand each ``.. public-module:: NAME`` line into an ``automodule`` of its members.

    Names that ``lumptrack`` itself exports are documented once, on the page of the
    ``lumptrack`` package (``api/lumptrack``), and left out of their module's page, so no
    object is described twice.
    """
    if _PUBLIC_MODULE not in source[0]:
        return
    import importlib

    import lumptrack

    # the lazy names (MujocoPlant) are not members of the package: documented in their module
    top = {id(vars(lumptrack)[name]) for name in lumptrack.__all__ if name in vars(lumptrack)}
    lines = []
    for line in source[0].splitlines():
        if not line.startswith(_PUBLIC_MODULE):
            lines.append(line)
            continue
        name = line.removeprefix(_PUBLIC_MODULE).strip()
        module = importlib.import_module(name)
        exported = [n for n in vars(module) if not n.startswith("_") and id(vars(module)[n]) in top]
        lines.append(f".. automodule:: {name}")
        lines.append("   :members:")
        if exported:
            lines.append(f"   :exclude-members: {', '.join(exported)}")
    source[0] = "\n".join(lines) + "\n"


def setup(app):
    app.connect("source-read", _fill_toctrees)
    app.connect("source-read", _public_modules)
    app.connect("autodoc-process-docstring", _escape_bars)
