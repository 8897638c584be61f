"""The ground module (qprender.arrays): the array types every layer shares, defined once and
importing nothing of qprender's, so that any module may import it without a circle."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import get_args

import numpy as np

from qprender import arrays

PACKAGE = Path(arrays.__file__).resolve().parent


def test_float_array_is_a_float64_ndarray() -> None:
    assert arrays.FloatArray.__origin__ is np.ndarray  # type: ignore[attr-defined]
    dtype = get_args(arrays.FloatArray)[1]
    assert get_args(dtype) == (np.float64,)


def test_the_ground_module_imports_nothing_of_qprender() -> None:
    tree = ast.parse((PACKAGE / "arrays.py").read_text(encoding="utf-8"))
    imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert imported and not [m for m in imported if m.startswith("qprender") or m == ""]


def test_no_other_module_defines_an_array_alias_of_its_own() -> None:
    """``FloatArray = …`` only in arrays.py (it was defined twice, in state.py and
    linalg.py); every other module imports it."""
    defined = []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            targets = (node.targets if isinstance(node, ast.Assign)
                       else [node.target] if isinstance(node, ast.AnnAssign) else [])
            if any(isinstance(t, ast.Name) and t.id == "FloatArray" for t in targets):
                defined.append(path.relative_to(PACKAGE).as_posix())
    assert defined == ["arrays.py"]
