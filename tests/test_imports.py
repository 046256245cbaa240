"""The workbench's GUI dependency goes one way: ``workbench.app`` -> ``web_panels`` -> ``workbench.server.bridge``.

Panels get everything they draw or offer from the bridge (snapshot, static info, its methods); ``workbench/server``
(and the rest of ``workbench`` except ``workbench/app.py``, which assembles the panels) never imports ``web_panels``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PANEL_ALLOWED = {"workbench.server.bridge"}
"""The only ``workbench`` module a panel may import (no exceptions)."""


def imported_names(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, dotted name) of everything an import in ``tree`` binds, top-level or inside a function:
    ``import a.b`` -> ``a.b``; ``from a.b import c, d`` -> ``a.b.c``, ``a.b.d`` (``c`` a submodule or a name)."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return out


def _under(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def panel_violations(source: str) -> list[str]:
    """``line: name`` of each ``workbench`` import outside ``PANEL_ALLOWED``."""
    return [f"{line}: {name}" for line, name in imported_names(ast.parse(source))
            if _under(name, "workbench") and not any(_under(name, a) for a in PANEL_ALLOWED)]


def test_the_checker_sees_every_form_of_import():
    src = ("import workbench.terrain.stairs\nfrom workbench.sensors.lidar import fov_frustum\n"
           "def f():\n    from workbench.server import catalog\n"
           "from workbench.server.bridge import Bridge, Snapshot\nfrom workbench.server import bridge\nimport numpy\n"
           "import workbench.server.bridge\n")
    bad = panel_violations(src)
    assert sorted(b.split(": ")[1] for b in bad) == ["workbench.sensors.lidar.fov_frustum", "workbench.server.catalog",
                                                    "workbench.terrain.stairs"], bad


def test_panels_import_only_the_bridge_from_workbench():
    files = sorted((ROOT / "web_panels").glob("*.py"))
    assert len(files) >= 10
    bad = [f"web_panels/{p.name}:{b}" for p in files for b in panel_violations(p.read_text())]
    assert not bad, "panels import workbench modules other than workbench.server.bridge:\n" + "\n".join(bad)


def test_nothing_in_workbench_but_the_app_imports_web_panels():
    files = [p for p in sorted((ROOT / "workbench").rglob("*.py")) if p != ROOT / "workbench" / "app.py"]
    assert any(p.parent.name == "server" for p in files)
    bad = [f"{p.relative_to(ROOT)}:{line}: {mod}" for p in files
           for line, mod in imported_names(ast.parse(p.read_text())) if _under(mod, "web_panels")]
    assert not bad, "\n".join(bad)
    app = [m for _, m in imported_names(ast.parse((ROOT / "workbench" / "app.py").read_text()))]
    assert any(m.startswith("web_panels") for m in app)  # the assembly is where this test says it is
