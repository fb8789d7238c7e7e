"""Docstrings of the public API: present, a one-line summary, every parameter documented.

In the manner of python-control's ``docstrings_test.py``. The objects checked are, in every
module of :mod:`itsense_cosim` (but ``__main__`` and :mod:`itsense_cosim.benchmarks`), the
module itself and each name of its ``__all__`` that the module defines: functions, classes,
and the public methods and properties of those classes. Each must follow these rules.

- It has a docstring; a method overriding a documented one inherits it (as
  :func:`inspect.getdoc` finds it), parameters included.
- Summary: the docstring's first paragraph is a single line of at most
  :data:`SUMMARY_MAX` characters that ends with a full stop (numpydoc: the summary is one
  line, then a blank line, then the extended description).
- Parameters: every parameter of a function's or method's signature (but ``self``, ``cls``,
  ``*args``, ``**kwargs`` and names starting with ``_``) is documented. With three or more
  such parameters each needs a numpydoc entry (``name : type``, or ``a, b : type``) in a
  ``Parameters`` or ``Other Parameters`` section; with one or two, an entry or a mention of
  the name in backquotes (```name``` or ````name````) anywhere in the docstring will do.
  Conversely every Parameters entry names a parameter of the signature, unless the function
  takes ``*args`` or ``**kwargs``.

The rules hold for every object, with no exceptions. Run this file as a script to print
every failure.
"""

import importlib
import inspect
import pkgutil
import re

import pytest

import itsense_cosim

SUMMARY_MAX = 97
"""Longest summary line: with the opening quotes, one 100-character line (the project's
line length, which ruff holds indented summaries to as well)."""

def _modules():
    """The package's modules that the test covers, imported, in walk order."""
    mods = [itsense_cosim]
    for info in pkgutil.walk_packages(itsense_cosim.__path__, "itsense_cosim."):
        if info.name.endswith(".__main__") or info.name.startswith("itsense_cosim.benchmarks"):
            continue
        mods.append(importlib.import_module(info.name))
    return mods


def _unwrap(member):
    """The function behind a class member, or None if it is not a method or property."""
    if isinstance(member, (staticmethod, classmethod)):
        member = member.__func__
    if isinstance(member, property):
        return member
    return member if inspect.isfunction(member) else None


def checked_objects():
    """``[(qualified name, object)]`` of every object the rules apply to."""
    out = []
    for mod in _modules():
        out.append((mod.__name__, mod))
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name, None)
            if getattr(obj, "__module__", None) != mod.__name__:
                continue  # re-exported: checked where it is defined
            if inspect.isfunction(obj):
                out.append((f"{mod.__name__}.{name}", obj))
            elif inspect.isclass(obj):
                out.append((f"{mod.__name__}.{name}", obj))
                for attr, member in vars(obj).items():
                    func = _unwrap(member)
                    if func is not None and not attr.startswith("_"):
                        out.append((f"{mod.__name__}.{name}.{attr}", func))
    return out


def _sections(doc: str) -> dict:
    """``{numpydoc section title: its lines}`` of a cleaned docstring."""
    lines = doc.splitlines()
    found, title = {}, None
    for i, line in enumerate(lines):
        underline = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and re.fullmatch(r"\s*-{3,}\s*", underline):
            title = line.strip()
            found[title] = []
        elif title is not None and not re.fullmatch(r"\s*-{3,}\s*", line):
            found[title].append(line)
    return found


def _entries(doc: str) -> set:
    """The parameter names with an entry in the Parameters or Other Parameters section."""
    names = set()
    for title in ("Parameters", "Other Parameters"):
        for line in _sections(doc).get(title, ()):
            if line[:1].isspace():
                continue  # a description, not an entry
            head = line.split(" : ", 1)[0].strip()
            if re.fullmatch(r"\*{0,2}\w+(\s*,\s*\*{0,2}\w+)*", head):
                names.update(n.strip().lstrip("*") for n in head.split(","))
    return names


def _parameters(func) -> list:
    """The parameter names of ``func`` that its docstring must document."""
    try:
        signature = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [name for name, par in signature.parameters.items()
            if name not in ("self", "cls") and not name.startswith("_") and par.kind not in skip]


def problems(obj) -> list:
    """What is wrong with the docstring of ``obj`` under the rules above, or []."""
    doc = inspect.getdoc(obj)  # a method overriding a documented one inherits its docstring
    if not doc or not doc.strip():
        return ["no docstring"]
    out = []
    paragraph = doc.split("\n\n", 1)[0].strip().splitlines()
    summary = paragraph[0]
    if len(paragraph) > 1:
        out.append("summary spans several lines")
    elif len(summary) > SUMMARY_MAX:
        out.append(f"summary is {len(summary)} > {SUMMARY_MAX} characters")
    elif not summary.endswith("."):
        out.append("summary does not end with a full stop")
    if inspect.isfunction(obj):
        params = _parameters(obj)
        entries = _entries(doc)
        if len(params) >= 3:
            missing = [p for p in params if p not in entries]
        else:
            missing = [p for p in params if p not in entries
                       and not re.search(rf"``?\*{{0,2}}{re.escape(p)}``?", doc)]
        if missing:
            kind = "no Parameters entry" if len(params) >= 3 else "not named"
            out.append(f"parameters {kind}: {', '.join(missing)}")
        signature = inspect.signature(obj).parameters
        if not any(par.kind in (par.VAR_POSITIONAL, par.VAR_KEYWORD)
                   for par in signature.values()):
            if unknown := sorted(entries - set(signature)):
                out.append(f"entries for no parameter: {', '.join(unknown)}")
    return out


_CHECKED = checked_objects()


@pytest.mark.parametrize("qualname, obj", _CHECKED, ids=[c[0] for c in _CHECKED])
def test_docstring(qualname, obj):
    assert problems(obj) == [], qualname


if __name__ == "__main__":
    for name, obj in _CHECKED:
        if issue := problems(obj):
            print(f"{name}: {'; '.join(issue)}")
