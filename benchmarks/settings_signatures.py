"""Count the public signatures that still carry the robust law's settings unpacked.

A signature counts when it is a public function or method (name without a leading
underscore, ``__init__`` included) of a public module (file name without one) and takes
two or more of the law's settings as separate parameters: A_e (``A_e``, ``a_e``), λ
(``lam``, ``estimator_gains``), the tracking gains (``K1``, ``K2``, ``tracking_gains``),
κ (``kappa``), the period (``Ts``) or the hold (``hold``). Functions nested in others are
not signatures of the package. A deprecated old form accepted by a decorator of the
deprecation table is not in the signature, so it is not counted.

Run: ``python benchmarks/settings_signatures.py [--list] [SRC]`` (default: this checkout's
``src/lumptrack``). The first run of this script was on the code before the settings
object was taken everywhere: 28.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

KINDS = {"A_e": "A_e", "a_e": "A_e", "lam": "λ", "estimator_gains": "λ", "K1": "K",
         "K2": "K", "tracking_gains": "K", "kappa": "κ", "Ts": "Ts", "hold": "hold"}  # fmt: skip


def unpacked_signatures(root: Path) -> list[str]:
    """``path:line name [kinds]`` of every counted signature under ``root``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        if path.name.startswith("_") and path.name != "__init__.py":
            continue
        tree = ast.parse(path.read_text())
        nodes = []
        for top in tree.body:
            if isinstance(top, ast.FunctionDef):
                nodes.append(top)
            elif isinstance(top, ast.ClassDef):
                nodes.extend(n for n in top.body if isinstance(n, ast.FunctionDef))
        for node in nodes:
            if node.name.startswith("_") and node.name != "__init__":
                continue
            a = node.args
            names = {x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)}
            kinds = sorted({KINDS[n] for n in names if n in KINDS})
            if len(kinds) >= 2:
                found.append(f"{path.relative_to(root)}:{node.lineno} {node.name} {kinds}")
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).resolve().parents[1] / "src" / "lumptrack"
    parser.add_argument("src", nargs="?", type=Path, default=default)
    parser.add_argument("--list", action="store_true", help="print every signature counted")
    args = parser.parse_args()
    found = unpacked_signatures(args.src)
    if args.list:
        print("\n".join(found))
    print(f"signatures carrying the law's settings unpacked: {len(found)}")


if __name__ == "__main__":
    main()
