"""Imports between jaxhrl's subpackages point one way (see jaxhrl/__init__.py)."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1] / "jaxhrl"
TOP = {"programs", "benchmarks"}  # the command-line layer may import anything
MAY_IMPORT = {
    "env": set(),
    "runs": {"env"},  # cli.py checks level ids
    "nets": {"env"},
    "rl": {"env", "nets"},
    "skills": {"env", "nets", "rl", "runs"},
    "teachers": {"env"},
    "planner": {"env", "nets", "rl", "skills", "teachers", "runs"},
}


def test_every_subpackage_imports_only_the_layers_below_it():
    packages = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    assert packages == set(MAY_IMPORT) | TOP
    wrong = []
    for path in ROOT.rglob("*.py"):
        package = path.relative_to(ROOT).parts[0]
        if package in TOP or package.endswith(".py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxhrl."):
                target = node.module.split(".")[1]
                if target != package and target not in MAY_IMPORT[package]:
                    wrong.append(f"{path.relative_to(ROOT)} imports {node.module}")
    assert not wrong, wrong


def test_every_subpackage_says_what_it_owns():
    for init in ROOT.glob("*/__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc.split()) > 15, init
