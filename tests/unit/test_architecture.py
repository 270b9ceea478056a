"""The import rules of docs/architecture.md, read from the source (AST), for experiment/, analysis/ and harness/
(rules 1 and 2 also for tests/):

1. nothing but ``experiment/rt/rig.py`` constructs a ``LoopCore`` (every condition runs through the Rig);
2. no ``_private`` name is used outside the module that defines it (attribute access on another object, or a
   ``from x import _name``);
3. ``experiment`` imports ``analysis`` only in its CLI entry points (``cmd_*.py``, ``cli.py``, ``bench/``);
4. the layers import downwards only (the table ``LAYER`` below; the protocol's contract modules -- instruments,
   constraints, yamlpos, schema -- count as the lowest layer, since the analysis reads the same files);
5. the harness is not part of the shipped packages (pyproject) and the product never imports it;
6. the test layout (tests/conftest.py): a unit test starts no process, calls no ``phri`` command line and uses no
   harness; a harness test uses the harness; no test edits ``sys.path``.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

from tests.paths import ROOT

PACKAGES = ("experiment", "analysis", "harness")

# layer of each module prefix: a module may import only from its own layer or a lower one
LAYER = {
    "experiment.errors": 0,
    "experiment.exports": 0,
    "experiment.resources": 0,
    "experiment.shm": 0,
    "experiment.protocol.instruments": 0,
    "experiment.protocol.constraints": 0,
    "experiment.protocol.yamlpos": 0,
    "experiment.protocol.schema": 0,
    "experiment.storage": 1,
    "experiment.tasks": 1,
    "experiment.control": 1,
    "experiment.devices": 1,
    "experiment.humans": 1,
    "experiment.rt": 2,
    "experiment.ui": 3,
    "experiment.protocol": 4,
    "experiment.parallel": 4,
    "analysis": 4,
    "experiment.bench": 5,
    "experiment.cli": 5,
    "experiment.__main__": 5,
    "harness": 6,
}


def modules(packages: tuple[str, ...] = PACKAGES) -> dict[str, tuple[Path, ast.Module]]:
    out = {}
    for pkg in packages:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            out[name] = (path, ast.parse(path.read_text(encoding="utf-8")))
    return out


MODULES = modules()
WITH_TESTS = {**MODULES, **modules(("tests",))}  # rules 1 and 2 hold for the tests too


def imports(name: str, tree: ast.Module) -> list[tuple[int, str, list[str]]]:
    """(line, imported module, imported names) of every import in the module, at any depth."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module, [a.name for a in node.names]))
    return out


def layer(module: str) -> int | None:
    best = None
    for prefix, n in LAYER.items():
        if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, n)
    return None if best is None else best[1]


def test_only_the_rig_constructs_a_loop_core() -> None:
    found = []
    for name, (path, tree) in WITH_TESTS.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                f = node.func
                called = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
                if called == "LoopCore" and name != "experiment.rt.rig":
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not found, f"LoopCore built outside experiment/rt/rig.py: {found}"


def defined_private(tree: ast.Module) -> set[str]:
    """The ``_names`` a module defines: functions, classes, assignments (also ``self._x = ...``), parameters."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out.add(node.name)
            if not isinstance(node, ast.ClassDef):
                out.update(a.arg for a in node.args.args + node.args.kwonlyargs)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            out.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
    return {n for n in out if n.startswith("_")}


def test_no_private_name_crosses_a_module_boundary() -> None:
    found = []
    for name, (path, tree) in WITH_TESTS.items():
        own = defined_private(tree)
        for node in ast.walk(tree):
            attr = None
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                    attr = node.attr
            elif (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "setattr", "hasattr")
            ):
                if (
                    len(node.args) > 1
                    and isinstance(node.args[1], ast.Constant)
                    and str(node.args[1].value).startswith("_")
                ):
                    attr = str(node.args[1].value)
            if attr is not None and attr not in own and not attr.startswith("__"):
                if (
                    isinstance(node, ast.Attribute)
                    and isinstance(node.value, ast.Name)
                    and node.value.id in ("sys", "os")
                ):
                    continue  # sys._getframe-like interpreter internals are not the project's names
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {attr}")
        for line, mod, names in imports(name, tree):
            if mod.split(".")[0] in (*PACKAGES, "tests"):
                found += [
                    f"{path.relative_to(ROOT)}:{line}: import {n}"
                    for n in names
                    if n.startswith("_") and not n.startswith("__")
                ]
    assert not found, "private names used outside their module:\n" + "\n".join(found)


def is_cli(name: str) -> bool:
    last = name.rsplit(".", 1)[-1]
    return (
        last.startswith("cmd_")
        or name in ("experiment.cli", "experiment.__main__")
        or name.startswith("experiment.bench")
    )


def test_experiment_imports_analysis_only_in_cli_entry_points() -> None:
    found = [
        f"{name}:{line}: {mod}"
        for name, (_, tree) in MODULES.items()
        if name.startswith("experiment") and not is_cli(name)
        for line, mod, _n in imports(name, tree)
        if mod == "analysis" or mod.startswith("analysis.")
    ]
    assert not found, found


def test_layers_import_downwards() -> None:
    found = []
    for name, (_, tree) in MODULES.items():
        own = layer(name)
        if own is None or is_cli(name):
            continue
        for line, mod, _n in imports(name, tree):
            theirs = layer(mod)
            if theirs is None or theirs <= own:
                continue
            found.append(f"{name}:{line} imports {mod} (layer {own} -> {theirs})")
    assert not found, "\n".join(found)


def test_harness_is_not_shipped_and_not_imported_by_the_product() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    include = cfg["tool"]["setuptools"]["packages"]["find"]["include"]
    assert not [p for p in include if p.startswith("harness")]
    found = [
        f"{name}:{line}"
        for name, (_, tree) in MODULES.items()
        if not name.startswith("harness") and name != "experiment.bench.cmd_bench"
        for line, mod, _n in imports(name, tree)
        if mod.split(".")[0] == "harness"
    ]
    assert not found, found


# what makes a test file an integration test (docs/architecture.md, tests/conftest.py): imports of these modules
STARTS_PROCESSES = ("subprocess", "multiprocessing", "experiment.cli", "experiment.rt.process", "harness")


def test_tests_sit_in_the_folder_their_imports_say() -> None:
    found = []
    for name, (path, tree) in modules(("tests",)).items():
        used = {mod for _l, mod, _n in imports(name, tree)}
        hits = sorted(m for m in used for p in STARTS_PROCESSES if m == p or m.startswith(p + "."))
        if name.startswith("tests.unit.") and hits:
            found.append(f"{path.relative_to(ROOT)}: a unit test importing {hits}")
        if name.startswith("tests.harness.test_") and not any(m.split(".")[0] == "harness" for m in used):
            found.append(f"{path.relative_to(ROOT)}: a harness test that does not use harness/")
        if any(
            isinstance(n, ast.Attribute) and n.attr == "path" and isinstance(n.value, ast.Name) and n.value.id == "sys"
            for n in ast.walk(tree)
        ):
            found.append(f"{path.relative_to(ROOT)}: edits sys.path")
    assert not found, "\n".join(found)
    assert not list((ROOT / "tests").glob("test_*.py")), "a test file outside tests/unit, integration, harness"
