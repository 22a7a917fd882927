"""The house's size limits (issue 27), read from the source: a module is read in one sitting.

No file of ``sensorcal_jax/`` or ``experiments/`` over 500 lines, no function over 100 lines (as
``ruff format`` lays them out; a function's lines run from its ``def`` to its last line).
"""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
FILES = sorted(p for d in ("sensorcal_jax", "experiments") for p in (ROOT / d).rglob("*.py"))
MAX_FILE, MAX_FUNCTION = 500, 100


def test_the_tree_is_there():
    assert len(FILES) > 100, ROOT


def test_no_file_over_500_lines():
    long = [f"{p.relative_to(ROOT)}: {n}" for p in FILES if (n := len(p.read_text().splitlines())) > MAX_FILE]
    assert not long, f"files over {MAX_FILE} lines (split them by what they do):\n" + "\n".join(long)


def test_no_function_over_100_lines():
    long = []
    for p in FILES:
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION:
                    long.append(f"{p.relative_to(ROOT)}:{node.lineno} {node.name}: {n}")
    assert not long, f"functions over {MAX_FUNCTION} lines:\n" + "\n".join(long)
