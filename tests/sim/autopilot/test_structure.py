"""How the mock autopilot is put together (issue 12): its modules import each other without a cycle
(counting imports under TYPE_CHECKING and inside functions), none imports the flight links, and
nothing asks which flavour it is (each difference is a hook of the Flavour)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import flightapp
from flightapp.sim import autopilot

PACKAGE = Path(autopilot.__file__).parent
PREFIX = "flightapp.sim.autopilot."


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at any depth of its syntax tree."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _graph() -> dict[str, set[str]]:
    mods = {p.stem: p for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    return {
        name: {m[len(PREFIX) :] for m in _imports(p) if m.startswith(PREFIX)} & mods.keys()
        for name, p in mods.items()
    }


def test_the_graph_sees_the_imports() -> None:
    g = _graph()
    assert {"vehicle", "flavour", "controllers"} <= g["mock"] | g["vehicle"]
    assert "flavour" in g["px4"]


def test_no_import_cycle() -> None:
    g = _graph()
    done: set[str] = set()

    def visit(node: str, path: list[str]) -> None:
        assert node not in path, " -> ".join([*path, node])
        if node in done:
            return
        for nxt in sorted(g[node]):
            visit(nxt, [*path, node])
        done.add(node)

    for node in sorted(g):
        visit(node, [])


def test_the_mock_does_not_import_the_flight_links() -> None:
    for p in PACKAGE.glob("*.py"):
        bad = {m for m in _imports(p) if m == "flightapp.links" or m.startswith("flightapp.links.")}
        assert not bad, f"{p.name} imports {sorted(bad)}"


def test_nothing_asks_which_flavour_it_is() -> None:
    """No `flavour.name == ...` anywhere in the package, and in the mock no test of a flavour
    string either. (The SITL world still picks field-kit parameter overrides by the configured
    flavour string: those move to the safety table's PX4 / ArduPilot rows, issue 12 section 1.)"""
    name_test = re.compile(r"flavour\.name\s*(==|!=|\bin\b)")
    string_test = re.compile(r"""(==|!=)\s*["'](px4|ardupilot)["']|["'](px4|ardupilot)["']\s*(==|!=)""")
    for p in Path(flightapp.__file__).parent.rglob("*.py"):
        in_mock = p.parent == PACKAGE
        for n, line in enumerate(p.read_text().splitlines(), 1):
            assert not name_test.search(line), f"{p}:{n}: {line.strip()}"
            assert not (in_mock and string_test.search(line)), f"{p}:{n}: {line.strip()}"
