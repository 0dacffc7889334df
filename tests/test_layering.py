"""The package's layers: every module imports only modules of its own layer or below.

The layers are written down in ``coalesce_lite/__init__.py`` (``LAYERS``); this test reads
every ``import`` of every module of the package (at module level and inside functions) and
fails on one that reaches a higher layer, on a module no layer names, and on a private name
(``_something``) imported from another module.
"""
import ast
from pathlib import Path

import pytest

import coalesce_lite
from coalesce_lite import LAYERS

PACKAGE = Path(coalesce_lite.__file__).resolve().parent


def _modules() -> dict:
    """``{dotted name below the package: path}`` of every module."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports_of(name: str, path: Path) -> list:
    """``(imported module, imported names)`` of every import of the package in one module."""
    tree = ast.parse(path.read_text())
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    package = [p for p in package if p]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                if node.module is None:          # from . import a, b: each name is a module
                    found += [(".".join(base + [a.name]), ()) for a in node.names]
                    continue
                found.append((".".join(base + node.module.split(".")), tuple(a.name for a in node.names)))
            elif node.module and node.module.split(".")[0] == "coalesce_lite":
                found.append((node.module.partition(".")[2], tuple(a.name for a in node.names)))
        elif isinstance(node, ast.Import):
            found += [(a.name.partition(".")[2], ()) for a in node.names
                      if a.name.split(".")[0] == "coalesce_lite"]
    return found


def _layer_of() -> dict:
    return {module: k for k, (_, modules) in enumerate(LAYERS) for module in modules}


def test_every_module_is_in_a_layer():
    layer = _layer_of()
    missing = sorted(set(_modules()) - set(layer) - {""})
    assert missing == [], f"modules that no layer of coalesce_lite.LAYERS names: {missing}"
    stale = sorted(set(layer) - set(_modules()))
    assert stale == [], f"LAYERS names modules that do not exist: {stale}"


@pytest.mark.parametrize("name", sorted(m for m in _modules() if m), ids=str)
def test_imports_point_down(name):
    layer = _layer_of()
    upward, private = [], []
    for target, names in imports_of(name, _modules()[name]):
        if target in ("", name) or target not in layer:
            continue
        if layer[target] > layer[name]:
            upward.append(f"{target} (layer {LAYERS[layer[target]][0]!r})")
        private += [f"{target}.{n}" for n in names if n.startswith("_") and not n.startswith("__")]
    assert upward == [], f"{name} (layer {LAYERS[layer[name]][0]!r}) imports from above: {upward}"
    assert private == [], f"{name} imports private names of other modules: {private}"


def test_the_scanner_sees_upward_and_private_imports(tmp_path):
    path = tmp_path / "metrics.py"
    path.write_text("from .assembly import _loop_distances\n"
                    "def f():\n    from . import train\n    import coalesce_lite.viz\n")
    found = imports_of("metrics", path)
    assert ("assembly", ("_loop_distances",)) in found
    assert ("train", ()) in found and ("viz", ()) in found
