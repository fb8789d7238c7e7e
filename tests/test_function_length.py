"""No function of the package is longer than :data:`MAX_LINES` lines (issue 25, part 5).

A function's length runs from its first decorator (or its ``def``) to its last line,
docstring, comments and blank lines included: what a reader has to scroll through. Nested
functions and methods count on their own and inside the function that holds them. The
reference is the source itself, walked with :mod:`ast`.
"""

import ast
from pathlib import Path

import itsense_cosim

PACKAGE = Path(itsense_cosim.__file__).parent

MAX_LINES = 80
"""Longest function allowed, in lines: about a screen."""

ALLOWED: dict[str, str] = {}
"""``{"path/of/module.py:qualified.name": why}`` of the functions still allowed to be longer
(none): an entry must leave when its function is split."""


def _functions(tree: ast.Module):
    """``(qualified name, node)`` of every function and method of ``tree``, nested ones too."""
    stack = [("", node) for node in tree.body]
    while stack:
        prefix, node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            name = f"{prefix}{node.name}"
            if not isinstance(node, ast.ClassDef):
                yield name, node
            stack.extend((f"{name}.", child) for child in ast.iter_child_nodes(node))
        else:
            stack.extend((prefix, child) for child in ast.iter_child_nodes(node))


def _length(node) -> int:
    start = min([node.lineno, *(d.lineno for d in node.decorator_list)])
    return node.end_lineno - start + 1


def long_functions() -> dict:
    """``{"module.py:qualified.name": length in lines}`` of the functions over the limit."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for name, node in _functions(tree):
            if (length := _length(node)) > MAX_LINES:
                found[f"{path.relative_to(PACKAGE.parent).as_posix()}:{name}"] = length
    return found


def test_no_function_over_the_limit():
    too_long = {k: v for k, v in long_functions().items() if k not in ALLOWED}
    assert too_long == {}, f"functions over {MAX_LINES} lines: split them"


def test_allowed_functions_are_still_long():
    """An allowed function that is now short enough, or gone, must leave :data:`ALLOWED`."""
    stale = sorted(set(ALLOWED) - set(long_functions()))
    assert stale == [], "remove from ALLOWED in tests/test_function_length.py"


def test_the_walk_measures_what_it_should():
    """The walk finds nested functions and methods, and counts decorators and docstrings."""
    source = ("class A:\n"
              "    @property\n"
              "    def m(self):\n"
              "        '''Doc.'''\n"
              "        def inner():\n"
              "            return 1\n"
              "        return inner()\n")
    lengths = {name: _length(node) for name, node in _functions(ast.parse(source))}
    assert lengths == {"A.m": 6, "A.m.inner": 2}
