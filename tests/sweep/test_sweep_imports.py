"""The sweep package's imports: no circle among its modules (every import counted: at the top, inside functions,
under TYPE_CHECKING), and every module imports first, alone, in a fresh interpreter."""

import ast
import subprocess
import sys
from pathlib import Path

import etasmc_sitl.sweep as sweep

PACKAGE = Path(sweep.__file__).parent
MODULES = sorted(f"etasmc_sitl.sweep.{p.stem}" for p in PACKAGE.glob("*.py") if p.stem != "__init__")


def imported(module: str) -> set[str]:
    """The modules of the sweep package that `module` imports, anywhere in its text."""
    tree = ast.parse((PACKAGE / f"{module.rsplit('.', 1)[1]}.py").read_text())
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        out |= {n for n in names if n in MODULES}
    return out - {module}


def test_no_import_circle_in_the_sweep_package():
    graph = {m: imported(m) for m in MODULES}
    assert graph["etasmc_sitl.sweep.protocol"] == set()           # the bottom: the protocol imports no sibling
    state: dict[str, str] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = "open"
        for n in sorted(graph[m]):
            assert state.get(n) != "open", "import circle: " + " -> ".join(path + [m, n])
            if n not in state:
                visit(n, path + [m])
        state[m] = "done"

    for m in MODULES:
        if m not in state:
            visit(m, [])


def test_every_module_imports_first_and_alone():
    procs = {m: subprocess.Popen([sys.executable, "-c", f"import {m}"], stderr=subprocess.PIPE, text=True)
             for m in MODULES}
    failed = {}
    for m, p in procs.items():
        _, err = p.communicate(timeout=120)
        if p.returncode:
            failed[m] = err.strip().splitlines()[-1]
    assert not failed, failed
