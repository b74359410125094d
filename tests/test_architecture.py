"""The layering, checked from the source (every import statement, at module level or inside a function):

- no import circle anywhere in etasmc_sitl/ (between modules);
- laws/ needs numpy and the standard library only: no pandas, jsbsim, pymavlink, mavsdk, numba or tomli_w,
  directly or through the project's modules it imports;
- nothing in etasmc_sitl/ imports analysis/ except the command layer (`*/cli.py` and the top-level cli.py);
- analysis/ reads run folders through runlog: it imports nothing of fleet, sweep, sim, shim or plant;
- the fleet sees vehicles only through MAVSDK: no plant, shim, jsbsim or pymavlink;
- the plant knows nothing of MAVLink or the laws; the shim nothing of JSBSim or the laws;
- the law registry owns each law's identity: no module outside laws/ (in etasmc_sitl/, analysis/, benchmarks/,
  missions/) compares a string to an algorithm name (`==`, `!=`, `in`, `not in`, `<=` against a constant or a
  literal tuple, list or set holding one; `.isin(...)` of such a literal; a `match` case on one) or keeps a
  per-name table of labels or colours (a dict literal keyed on two or more names whose values are strings): it
  asks the `Law` (`law.adaptive`, `law.role`, `law.label`, `registry.proposed_law()`, ...).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from etasmc_sitl.laws.registry import ALGORITHMS

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN_IN_LAWS = {"pandas", "jsbsim", "pymavlink", "mavsdk", "numba", "tomli_w"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, module: str) -> set[str]:
    """Every name this file imports from (absolute; `from X import y` yields X and X.y: `_graph` keeps X.y
    when it is a module of the project, as in `from etasmc_sitl.laws import registry`, else X)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            out.add(name)
            out |= {f"{name}.{a.name}" for a in node.names}
    return out


def _graph(packages=("etasmc_sitl", "analysis")) -> dict[str, set[str]]:
    files = {}
    for pkg in packages:
        for path in (ROOT / pkg).rglob("*.py"):
            if "examples" not in path.parts:
                files[_module_name(path)] = path
    graph = {}
    for mod, path in files.items():
        names = _imports(path, mod)
        deps = set()
        for name in names:
            top = name.split(".")[0]
            if top not in packages:
                deps.add(top)
                continue
            if any(n.startswith(name + ".") and n in files for n in names):
                continue      # `from pkg import module`: the dependency is the module, not pkg/__init__
            parts = name.split(".")          # the longest prefix that is a module of the project
            while parts and ".".join(parts) not in files:
                parts.pop()
            if parts and ".".join(parts) != mod:
                deps.add(".".join(parts))
        graph[mod] = deps
    return graph


GRAPH = _graph()


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def _reachable(start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        v = todo.pop()
        for w in GRAPH.get(v, ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def _project(pkg: str) -> list[str]:
    return [m for m in GRAPH if m == pkg or m.startswith(pkg + ".")]


def test_the_checker_sees_imports():
    assert "etasmc_sitl.laws.registry" in GRAPH["etasmc_sitl.numerics.engine"]
    assert "numpy" in GRAPH["etasmc_sitl.laws.proposed"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle():
    assert _cycles(GRAPH) == []


@pytest.mark.parametrize("module", _project("etasmc_sitl.laws"))
def test_laws_need_numpy_and_the_standard_library_only(module):
    bad = FORBIDDEN_IN_LAWS & _reachable(module)
    assert not bad, f"{module} reaches {sorted(bad)}"


def test_only_the_command_layer_imports_analysis():
    bad = [m for m in _project("etasmc_sitl") if not m.endswith(".cli") and m != "etasmc_sitl.cli"
           and any(d == "analysis" or d.startswith("analysis.") for d in GRAPH[m])]
    assert not bad, bad


@pytest.mark.parametrize("package, forbidden", [
    ("analysis", {"etasmc_sitl.fleet", "etasmc_sitl.sweep", "etasmc_sitl.sim", "etasmc_sitl.shim",
                  "etasmc_sitl.plant", "mavsdk", "jsbsim", "pymavlink"}),
    ("etasmc_sitl.fleet", {"etasmc_sitl.plant", "etasmc_sitl.shim", "jsbsim", "pymavlink"}),
    ("etasmc_sitl.plant", {"pymavlink", "mavsdk", "etasmc_sitl.laws", "etasmc_sitl.shim", "etasmc_sitl.fleet"}),
    ("etasmc_sitl.shim", {"jsbsim", "etasmc_sitl.laws", "etasmc_sitl.fleet", "mavsdk"}),
])
def test_layers(package, forbidden):
    bad = {}
    for m in _project(package):
        if m.endswith(".cli"):
            continue      # the command layer assembles
        hits = {d for d in GRAPH[m] if any(d == f or d.startswith(f + ".") for f in forbidden)}
        if hits:
            bad[m] = sorted(hits)
    assert not bad, bad


# ------------------------------------------------------------------ size and structured concurrency (issue 21)
MAX_LINES = 500
SOURCE_DIRS = ("etasmc_sitl", "analysis")


def test_no_source_file_over_500_lines():
    long = {str(p.relative_to(ROOT)): n for d in SOURCE_DIRS for p in (ROOT / d).rglob("*.py")
            if "examples" not in p.parts and (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"split these files (at most {MAX_LINES} lines each): {long}"


def _unstructured_tasks(tree: ast.AST) -> list[int]:
    """Lines that start a task outside a task group: asyncio.ensure_future / create_task / gather, or a loop's
    create_task (`loop.create_task`, `get_running_loop().create_task`); a TaskGroup's `tg.create_task` is fine."""
    bad = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
            continue
        name, owner = node.func.attr, node.func.value
        owner_name = owner.id if isinstance(owner, ast.Name) else owner.attr if isinstance(owner, ast.Attribute) else \
            owner.func.attr if isinstance(owner, ast.Call) and isinstance(owner.func, ast.Attribute) else ""
        if name in ("ensure_future", "gather") or (name == "create_task" and owner_name in
                                                   ("asyncio", "loop", "_loop", "get_running_loop", "get_event_loop")):
            bad.append(node.lineno)
    return bad


def test_fleet_starts_no_task_outside_a_task_group():
    found = {}
    for p in (ROOT / "etasmc_sitl" / "fleet").rglob("*.py"):
        lines = _unstructured_tasks(ast.parse(p.read_text()))
        if lines:
            found[str(p.relative_to(ROOT))] = lines
    assert not found, f"tasks started outside a TaskGroup (etasmc_sitl.fleet.tasks has the helpers): {found}"


def test_the_task_check_finds_what_it_forbids():
    src = ("import asyncio\nasync def f(loop, tg):\n    asyncio.ensure_future(g())\n    asyncio.create_task(g())\n"
           "    await asyncio.gather(g())\n    loop.create_task(g())\n    asyncio.get_running_loop().create_task(g())\n"
           "    tg.create_task(g())\n")
    assert sorted(_unstructured_tasks(ast.parse(src))) == [3, 4, 5, 6, 7]


# -- the registry owns each law's identity -------------------------------------------------------------------

NAME_CHECKED = ("etasmc_sitl", "analysis", "benchmarks", "missions")


def _names_in(node: ast.AST, names: frozenset[str]) -> set[str]:
    """The algorithm names a literal holds: a string constant, or a tuple, list or set literal of them."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value} & names
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return set().union(*(_names_in(e, names) for e in node.elts)) if node.elts else set()
    return set()


def _is_text(node: ast.AST) -> bool:
    """A string constant, or a tuple of them (a label, a colour, a style)."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str)
    return isinstance(node, ast.Tuple) and all(_is_text(e) for e in node.elts)


def name_dispatch(source: str, names=ALGORITHMS) -> list[tuple[int, str]]:
    """(line, what) for every comparison with an algorithm name, and every per-name table of labels or
    colours, in `source`."""
    names = frozenset(names)
    hits = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            found = set().union(*(_names_in(x, names) for x in (node.left, *node.comparators)))
            if found:
                hits.append((node.lineno, f"compares with {sorted(found)}"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "isin":
            found = set().union(*(_names_in(a, names) for a in node.args))
            if found:
                hits.append((node.lineno, f".isin({sorted(found)})"))
        elif isinstance(node, ast.match_case):
            found = {n.value.value for n in ast.walk(node.pattern)
                     if isinstance(n, ast.MatchValue) and isinstance(n.value, ast.Constant)} & names
            if found:
                hits.append((node.pattern.lineno, f"case {sorted(found)}"))
        elif isinstance(node, ast.Dict):
            keyed = {k.value for k in node.keys if isinstance(k, ast.Constant) and k.value in names}
            if len(keyed) >= 2 and all(_is_text(v) for v in node.values):
                hits.append((node.lineno, f"a per-name table (labels, colours, layouts) keyed on {sorted(keyed)}"))
    return hits


def _name_checked_files(root: Path = ROOT) -> list[Path]:
    out = []
    for pkg in NAME_CHECKED:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).parts
            if rel[:2] != ("etasmc_sitl", "laws") and "examples" not in rel:
                out.append(path)
    return out


def names_outside_the_registry(root: Path = ROOT) -> dict[str, list[tuple[int, str]]]:
    """Every hit of `name_dispatch` outside etasmc_sitl/laws/, by file (relative to `root`)."""
    found = {}
    for path in _name_checked_files(root):
        hits = name_dispatch(path.read_text())
        if hits:
            found[str(path.relative_to(root))] = hits
    return found


@pytest.mark.parametrize("source, expected", [
    ('if alg == "proposed": pass', 1),
    ('x = "alg37" in algorithms', 1),
    ('x = a != "alg27"', 1),
    ('x = alg not in ("proposed", "alg37")', 1),
    ('x = {"proposed", "alg37"} <= set(algs)', 1),
    ('x = ("proposed", "alg37", "both") in shares', 1),
    ('x = df["law"].isin(("proposed", "alg37"))', 1),
    ('match alg:\n    case "alg37":\n        pass', 1),
    ('LABELS = {"proposed": "proposed", "alg37": "Alg 37"}', 1),
    ('STYLE = {"proposed": ("tab:red", "o"), "alg27": ("tab:green", "^")}', 1),
    # values are fine: a list of algorithms to run, a call with a name, the paper's numbers keyed by name
    ('algorithms = ["proposed", "alg37"]\nsimulate(sc, "alg37")\nfor a in ("proposed", "alg37"): pass', 0),
    ('PAPER = {"proposed": ([128], [0.7]), "alg37": ([336], [0.4])}', 0),
    ('x = alg == law.name or "alg37_D" in row or mode == "proposals"', 0),
])
def test_the_name_checker_sees_comparisons_and_tables(source, expected):
    assert len(name_dispatch(source)) == expected, name_dispatch(source)


def test_the_name_checker_reads_every_package():
    files = {str(p.relative_to(ROOT)) for p in _name_checked_files()}
    assert {"analysis/compare.py", "benchmarks/fleet.py", "missions/tune_proposed.py",
            "etasmc_sitl/numerics/kernels.py"} <= files
    assert not any(f.startswith("etasmc_sitl/laws/") for f in files)


def test_no_module_outside_the_laws_dispatches_on_an_algorithm_name():
    found = names_outside_the_registry()
    assert not found, "\n".join(f"{f}:{line}: {what}" for f, hits in found.items() for line, what in hits)


def test_every_package_of_the_source_is_in_the_wheel():
    """A folder of modules the wheel leaves out installs without complaint and fails at the first import
    (`fleet/link/` once did): every one under etasmc_sitl/ and analysis/ has its __init__.py and is listed."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {p.parent for top in ("etasmc_sitl", "analysis") for p in (ROOT / top).rglob("*.py")}
    for folder in sorted(folders):
        name = ".".join(folder.relative_to(ROOT).parts)
        assert (folder / "__init__.py").is_file(), f"{name} has no __init__.py"
        assert name in listed, f"{name} is not in pyproject.toml's [tool.setuptools] packages"
