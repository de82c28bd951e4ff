"""Tests for gbrom.execution.sources.import_closure on a small synthetic package."""

from __future__ import annotations

import pytest

from gbrom.execution.sources import import_closure


@pytest.fixture()
def package(tmp_path):
    root = tmp_path / "pkg"
    files = {
        "__init__.py": "from .a import f\n",
        "a.py": "import numpy\nfrom .sub.b import g\n\ndef f():\n    from .lazy_in_function import h\n",
        "sub/__init__.py": "",
        "sub/b.py": "from .. import c\nfrom ..d import name_not_module\n",
        "c.py": "import pkg.e\n",
        "d.py": "name_not_module = 1\n",
        "e.py": "",
        "lazy_in_function.py": "",
        "hidden.py": "",
        "by_importlib.py": "import importlib\nimportlib.import_module('.hidden', __package__)\n",
        "offline.py": "from .by_importlib import x\n",
    }
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def test_closure_follows_relative_absolute_and_in_function_imports_and_parents(package):
    closure = import_closure(package, ["sub.b"])
    # sub.b -> "" (parent), sub (parent), c (from .. import c), d; c -> e (absolute); "" -> a -> lazy_in_function
    assert list(closure) == ["", "a", "c", "d", "e", "lazy_in_function", "sub", "sub.b"]
    assert closure["sub.b"] == package / "sub" / "b.py"
    assert closure["sub"] == package / "sub" / "__init__.py"


def test_closure_does_not_follow_importlib(package):
    closure = import_closure(package, ["by_importlib"])
    assert "hidden" not in closure and "offline" not in closure
    assert "by_importlib" in closure


def test_missing_modules_are_errors(package):
    with pytest.raises(ValueError, match="'nowhere' not found"):
        import_closure(package, ["nowhere"])
    (package / "broken.py").write_text("from .gone import x\n")
    with pytest.raises(ValueError, match="'gone' not found"):
        import_closure(package, ["broken"])
