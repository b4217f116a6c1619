"""Tests of the layout: layers import only downwards, plants and controllers never import
each other, and no import cycle (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bws_mj", "controllers", "analysis")

#: Module prefix -> (floor, group). A module may import from a lower floor, or from its own
#: floor within its own group. The longest matching prefix decides.
LAYERS = {
    "bws_mj": (0, "base"),
    "bws_mj.errors": (0, "base"),
    "bws_mj.numba_cache": (0, "base"),  # numba's cache folder and lock, set up as numba is imported
    "bws_mj.params": (0, "base"),
    "bws_mj.signals": (0, "base"),
    "bws_mj.record": (0, "base"),  # named records of the compiled arrays
    "bws_mj.interrupts": (0, "base"),
    "bws_mj.progress": (0, "base"),  # progress lines of long commands
    "bws_mj.runlabel": (0, "base"),  # the name of the run in progress (for its messages)
    "bws_mj.state": (0, "base"),  # one plant's or controller's state copied and restored
    "bws_mj.scenarios": (1, "scenarios"),
    "bws_mj.runspec": (2, "runspec"),  # the one description of a run (RunSpec)
    "bws_mj.plants": (2, "plants"),
    "controllers": (2, "controllers"),
    "bws_mj.loop": (3, "loop"),
    "bws_mj.loop.borrowed": (3, "loop"),  # uncounted arrays for the compiled driver
    "bws_mj.stability": (3, "loop"),
    "bws_mj.suite": (3, "suite"),
    "bws_mj.results": (4, "records"),
    "bws_mj.runner": (4, "records"),
    "bws_mj.rundir": (4, "records"),
    "bws_mj.estimate": (4, "records"),
    "bws_mj.mcap": (4, "records"),
    "bws_mj.render": (4, "records"),
    "bws_mj.htmlreport": (4, "records"),  # a report's Markdown as its HTML page
    "bws_mj.rundesign": (4, "records"),  # the design check and the rate of a run
    "analysis": (5, "analysis"),
    # Campaigns: a point is a RunSpec, made from its named options (bws_mj.sweep.options).
    "bws_mj.sweep": (6, "sweep"),
    "bws_mj.commands": (7, "commands"),
    "bws_mj.cli": (7, "commands"),
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            found[module_name(path)] = path
    return found


def layer(name: str) -> tuple[int, str]:
    best = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len, default=None)
    if best is None or (best == "bws_mj" and name != "bws_mj"):
        raise AssertionError(f"module {name} has no layer in tests/test_architecture.py LAYERS")
    return LAYERS[best]


def imports(name: str, path: Path) -> set[str]:
    """Returns the project modules that ``name`` imports anywhere (also inside functions)."""
    out = set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the package
                base = name.split(".")[: -node.level] if path.name != "__init__.py" else (
                    name.split(".")[: len(name.split(".")) - node.level + 1])
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    known = modules()
    return {m for m in out if m in known and m != name}


MODULES = modules()


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_imports_upwards(name):
    floor, group = layer(name)
    for dep in imports(name, MODULES[name]):
        if name.startswith(dep + ".") or dep == "bws_mj":
            continue  # a package's own __init__ (bws_mj: the version)
        dfloor, dgroup = layer(dep)
        assert dfloor < floor or (dfloor == floor and dgroup == group), (
            f"{name} (floor {floor}, {group}) imports {dep} (floor {dfloor}, {dgroup}): "
            "upwards or sideways; see docs/architecture.md"
        )


def test_plants_and_controllers_never_import_each_other():
    for name, path in MODULES.items():
        deps = imports(name, path)
        if name.startswith("bws_mj.plants"):
            assert not any(d.startswith("controllers") for d in deps), name
        if name.startswith("controllers"):
            assert not any(d.startswith("bws_mj.plants") for d in deps), name


def test_no_import_cycle():
    graph = {n: {d for d in imports(n, p) if not n.startswith(d + ".")} for n, p in MODULES.items()}
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for d in graph[n]:
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d, stack + [d])
        state[n] = 2

    for n in graph:
        if n not in state:
            visit(n, [n])


def test_the_checker_sees_an_upward_import(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("from bws_mj.loop import simulate\nimport analysis.reproduce\n")
    assert imports("controllers.x", bad) >= {"bws_mj.loop", "analysis.reproduce"}
    assert layer("bws_mj.loop")[0] > layer("controllers.x")[0]


def test_every_python_package_is_installed():
    # The install lists its packages by name (pyproject.toml [tool.setuptools] packages): a
    # package missing there is absent from the installed wheel, although every test that
    # imports the source tree passes.
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(project["tool"]["setuptools"]["packages"])
    found = {module_name(p) for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")}
    assert found - listed == set(), f"packages not in pyproject.toml: {sorted(found - listed)}"
