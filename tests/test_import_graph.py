"""The import graph of lmkf_gym's modules, read from the source with ``ast`` (imports inside
functions included): it has no circle, and an import inside a function is there only to defer
something a caller may not have or may not want to load.

An import inside a function is allowed when it

* loads an optional extra (:data:`OPTIONAL_EXTRAS`, the ``[project.optional-dependencies]`` of
  pyproject.toml) and a comment on its line or the line above names the extra; or
* sits in a module that a command's parser loads (the top-level import closure of
  ``experiments.cli`` and of every module in ``SUBCOMMANDS``) and keeps a heavy package
  (:data:`HEAVY`) out of it: what it imports loads one that the module itself does not already
  load. A comment says so. This keeps ``lmkf-gym CMD --help`` from loading the simulator or
  matplotlib.

Anything else belongs at the top of the module.
"""

from __future__ import annotations

import ast
import functools
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDERS = ("models", "lmkf", "envs", "agents", "experiments")
PKG = "lmkf_gym"
#: import names of the optional extras (pyproject.toml), with the name a comment may use
OPTIONAL_EXTRAS = {"torch": "torch", "stable_baselines3": "stable_baselines3", "rliable": "rliable",
                   "gtsam": "gtsam", "dask": "dask", "distributed": "dask", "moviepy": "moviepy",
                   "imageio": "imageio", "py_spy": "py-spy"}
#: required packages a parser module may defer: what building the parser must not import
#: (tests/experiments/test_cli_help.py, whose list also has the optional extras)
HEAVY = ("mujoco", "scipy", "matplotlib", "gymnasium", "filterpy", "pandas")


def _modules() -> dict[str, str]:
    mods = {}
    for folder in FOLDERS:
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            for fn in filenames:
                if fn.endswith(".py"):
                    rel = os.path.relpath(os.path.join(dirpath, fn), ROOT)[:-3].replace(os.sep, ".")
                    mods[f"{PKG}.{rel.removesuffix('.__init__')}"] = os.path.join(dirpath, fn)
    return mods


MODULES = _modules()


class Import:
    def __init__(self, module, line, targets, in_function, text):
        self.module, self.line, self.targets, self.text = module, line, targets, text
        self.in_function = bool(in_function)
        self.function = in_function or None   # the name of the outermost function around it


def _project_module(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: str) -> list[Import]:
    with open(path, encoding="utf-8") as f:
        src = f.read()
    tree = ast.parse(src)
    lines = src.splitlines(keepends=True)
    package = module if path.endswith("__init__.py") else module.rpartition(".")[0]
    out = []

    def comment_above(line):
        """The comment lines right above ``line`` (1-based)."""
        above = []
        while line - 2 >= 0 and lines[line - 2].strip().startswith("#"):
            above.insert(0, lines[line - 2])
            line -= 1
        return above

    def visit(node, in_function):
        fn = in_function or (getattr(node, "name", "<lambda>")
                             if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)) else "")
        for name, value in ast.iter_fields(node):
            items = value if isinstance(value, list) else [value]
            prev, run = None, []
            for child in items:
                if not isinstance(child, ast.AST):
                    continue
                if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                    prev = None
                    continue   # annotations only: not run
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    if isinstance(child, ast.Import):
                        targets = [a.name for a in child.names]
                    else:
                        base = child.module or ""
                        if child.level:
                            parts = package.split(".")
                            parts = parts[:len(parts) - child.level + 1]
                            base = ".".join(parts + ([base] if base else []))
                        targets = [f"{base}.{a.name}" for a in child.names]
                    # a run of imports shares the comment above its first one
                    if not (isinstance(prev, (ast.Import, ast.ImportFrom)) and prev.end_lineno == child.lineno - 1):
                        run = comment_above(child.lineno)
                    text = "".join(run) + "".join(lines[child.lineno - 1:child.end_lineno])
                    out.append(Import(module, child.lineno, targets, fn, text))
                else:
                    visit(child, fn)
                prev = child

    visit(tree, "")
    return out


IMPORTS = {m: _imports(m, p) for m, p in MODULES.items()}


#: functions of lmkf.registry that import estimator modules by name (importlib)
_REGISTRY_LOADERS = {"estimator_class", "slam_estimators", "build", "make_estimator"}


def _dynamic(path: str) -> set[str]:
    """The estimator modules a module imports at its top by calling the registry there (e.g.
    ``LABELS = {n: estimator_class(n).label ...}``): the registry imports them by name."""
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    top = [n for n in tree.body if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    calls = {getattr(c.func, "id", getattr(c.func, "attr", None)) for n in top for c in ast.walk(n)
             if isinstance(c, ast.Call)}
    if not calls & _REGISTRY_LOADERS:
        return set()
    registry = ast.parse(open(MODULES[f"{PKG}.lmkf.registry"], encoding="utf-8").read())
    return {n.value for n in ast.walk(registry) if isinstance(n, ast.Constant) and n.value in MODULES}


DYNAMIC = {m: _dynamic(p) for m, p in MODULES.items()}


def _edges(*, in_functions: bool, packages: bool = False) -> dict[str, set[str]]:
    """Module -> the project modules it imports; with ``packages`` (what importing it may load),
    also the packages above each (importing ``a.b.c`` runs ``a/__init__.py`` and
    ``a/b/__init__.py`` first) and the estimator modules the registry imports for it (:func:`_dynamic`)."""
    edges = {m: set(DYNAMIC[m]) if packages else set() for m in MODULES}
    for m, imps in IMPORTS.items():
        for imp in imps:
            if imp.in_function and not in_functions:
                continue
            for t in imp.targets:
                p = _project_module(t)
                if p is not None and p != m:
                    edges[m].add(p)
                while packages and p is not None and "." in p[len(PKG) + 1:]:
                    p = p.rpartition(".")[0]
                    if p != m:
                        edges[m].add(p)
    return edges


def _closure(module: str, edges) -> set[str]:
    """``module``, the packages above it and everything they import (by ``edges``)."""
    todo = [module]
    while "." in todo[-1][len(PKG) + 1:]:
        todo.append(todo[-1].rpartition(".")[0])
    seen = set()
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += edges[m]
    return seen


def _external(modules) -> set[str]:
    """The third-party modules (dotted, as imported) that importing ``modules`` loads."""
    out = set()
    for m in modules:
        for imp in IMPORTS.get(m, ()):
            if not imp.in_function:
                out |= {t for t in imp.targets if not t.startswith(PKG + ".")}
    return out


def _heavy(names) -> set[str]:
    return {h for h in HEAVY for n in names if n == h or n.startswith(h + ".")}


def _cycle(edges) -> list[str] | None:
    state, stack = {}, []

    def dfs(v):
        state[v] = 1
        stack.append(v)
        for w in sorted(edges[v]):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state:
                found = dfs(w)
                if found:
                    return found
        state[v] = 2
        stack.pop()
        return None

    for v in sorted(edges):
        if v not in state:
            found = dfs(v)
            if found:
                return found
    return None


def _tuple_of(module: str, name: str) -> tuple:
    """The value of the tuple of strings ``name`` assigned at the top of ``module``."""
    tree = ast.parse(open(MODULES[module], encoding="utf-8").read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{module} assigns no {name}")


def _parser_modules() -> set[str]:
    """The modules a parser of ``lmkf-gym`` imports (``experiments.cli``, its SUBCOMMANDS, the
    benchmarks), with everything they import at the top."""
    names = {f"{PKG}.experiments.cli"} | set(_tuple_of(f"{PKG}.experiments.cli", "SUBCOMMANDS"))
    # the benchmarks' modules are imported by name when the ``bench`` parser is built
    names |= {f"{PKG}.experiments.bench.{b}" for b in _tuple_of(f"{PKG}.experiments.bench", "BENCHMARKS")}
    top = _edges(in_functions=False, packages=True)
    found, todo = set(), [n for n in names if n in MODULES]
    while todo:   # and what their add_parser / add_arguments import while the parser is built
        new = _closure(todo.pop(), top) - found
        found |= new
        todo += [t for m in new for i in IMPORTS[m] if i.function in ("add_parser", "add_arguments")
                 for t in map(_project_module, i.targets) if t and t not in found]
    return found


def test_the_graph_is_read_from_every_module():
    assert f"{PKG}.lmkf.ekf" in MODULES and f"{PKG}.experiments.cli" in MODULES
    edges = _edges(in_functions=True)
    assert f"{PKG}.lmkf.registry" in edges[f"{PKG}.lmkf"]
    assert sum(map(len, edges.values())) > 200


def test_no_import_circle_counting_imports_inside_functions():
    cycle = _cycle(_edges(in_functions=True))
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_a_cycle_is_found_when_there_is_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_imports_inside_functions_only_defer_an_optional_extra_or_a_heavy_package():
    top = _edges(in_functions=False, packages=True)
    parser_modules = _parser_modules()
    bad = []
    for m, imps in IMPORTS.items():
        for imp in (i for i in imps if i.in_function):
            comment = " ".join(re.findall(r"#(.*)", imp.text))
            names = {t.split(".")[0] for t in imp.targets if not t.startswith(PKG + ".")}
            extras = {OPTIONAL_EXTRAS[n] for n in names if n in OPTIONAL_EXTRAS}
            if extras and all(e in comment for e in extras):
                continue
            if m in parser_modules and comment:
                loads = {t for t in imp.targets if not t.startswith(PKG + ".")}
                for t in imp.targets:
                    p = _project_module(t)
                    if p is not None:
                        loads |= _external(_closure(p, top))
                if _heavy(loads) - _heavy(_external(_closure(m, top))):
                    continue
            bad.append(f"{os.path.relpath(MODULES[m], ROOT)}:{imp.line}: {imp.text.splitlines()[-1].strip()}")
    assert not bad, f"{len(bad)} imports inside functions that belong at the top:\n" + "\n".join(bad)


@functools.cache
def _top_level_names(module: str) -> set[str]:
    tree = ast.parse(open(MODULES[module], encoding="utf-8").read())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, (ast.Name)) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
    return names


def test_every_project_import_names_a_module_or_a_name_it_defines():
    """A moved or renamed module leaves no import of it behind (not even inside a function)."""
    bad = []
    for m, imps in IMPORTS.items():
        for imp in imps:
            for t in (t for t in imp.targets if t.startswith(PKG + ".")):
                p = _project_module(t)
                rest = t[len(p) + 1:] if p and t != p else ""
                if p is None or "." in rest or (rest and rest not in _top_level_names(p)):
                    bad.append(f"{os.path.relpath(MODULES[m], ROOT)}:{imp.line}: {t}")
    assert not bad, "\n".join(bad)
