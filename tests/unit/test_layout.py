"""The layout is the architecture: who may import whom, and one name per module and class.

- ``common/`` holds every contract and what several roles share; it imports
  nothing of ``services/``.
- A package under ``services/`` imports ``common/`` and itself only;
  ``services/cli.py`` alone assembles them all.
- No two modules, and no two classes, share a name.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("common", "services")


def _modules() -> list[Path]:
    return sorted(p for top in PACKAGES for p in (REPO / top).rglob("*.py"))


def _name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """Every module ``path`` imports (relative imports resolved), with its line."""
    tree = ast.parse(path.read_text(), str(path))
    here = _name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((node.lineno, module))
            # ``from services import robot`` imports the package services.robot.
            out.extend((node.lineno, f"{module}.{a.name}") for a in node.names)
    return out


def layering_violations(path: Path) -> list[str]:
    rel = path.relative_to(REPO)
    top = rel.parts[0]
    own = rel.parts[1] if top == "services" and len(rel.parts) > 2 else rel.stem
    bad = []
    for line, module in imports_of(path):
        parts = module.split(".")
        if parts[0] != "services" or len(parts) < 2:
            continue
        if top == "common":
            bad.append(f"{rel}:{line} imports {module}: common/ must not import services/")
        elif rel == Path("services/cli.py"):
            continue  # the one place that assembles the packages
        elif parts[1] == "cli":
            bad.append(f"{rel}:{line} imports {module}: upwards, into the command line")
        elif parts[1] != own and (REPO / "services" / parts[1]).exists():
            bad.append(f"{rel}:{line} imports {module}: another role's package")
    return bad


def test_roles_import_common_and_themselves_only() -> None:
    bad = [v for p in _modules() for v in layering_violations(p)]
    assert bad == [], "\n".join(bad)


def test_the_check_sees_what_it_forbids(tmp_path: Path) -> None:
    """The walk finds every kind of import it must refuse (else the test above cannot fail)."""
    role = REPO / "services" / "navigation" / "_probe.py"
    shared = REPO / "common" / "_probe.py"
    try:
        role.write_text("def f():\n    from services.robot.primitives import Motion\n"
                        "from services import mapping\nimport services.cli\n"
                        "from ..viewer import render\nfrom . import navigator\n")
        shared.write_text("from services.robot import dispatch\n")
        found = layering_violations(role) + layering_violations(shared)
    finally:
        role.unlink(missing_ok=True)
        shared.unlink(missing_ok=True)
    assert any("services.robot.primitives" in v for v in found)  # inside a function too
    assert any("services.mapping" in v for v in found)
    assert any("services.cli" in v and "upwards" in v for v in found)
    assert any("services.viewer.render" in v for v in found)  # a relative import, resolved
    assert not any("services.navigation.navigator" in v for v in found)  # itself: allowed
    assert any("common/_probe.py" in v for v in found)


def test_no_two_modules_share_a_name() -> None:
    seen: dict[str, list[str]] = defaultdict(list)
    for path in _modules() + sorted((REPO / "tests" / "support").glob("*.py")) + \
            sorted((REPO / "bench").glob("*.py")):
        if path.stem not in ("__init__", "__main__"):
            seen[path.stem].append(str(path.relative_to(REPO)))
    twice = {name: where for name, where in seen.items() if len(where) > 1}
    assert twice == {}


def test_no_two_classes_share_a_name() -> None:
    seen: dict[str, list[str]] = defaultdict(list)
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                seen[node.name].append(f"{path.relative_to(REPO)}:{node.lineno}")
    twice = {name: where for name, where in seen.items() if len(where) > 1}
    assert twice == {}
