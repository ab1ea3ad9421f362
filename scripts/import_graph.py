"""Import cycles and function-local imports of the package, read from the source (ast; no import).

    python scripts/import_graph.py            # the figures
    python scripts/import_graph.py --local    # also list every function-local internal import
    python scripts/import_graph.py --cost [PATH...]   # and what each would add at module level

``--cost`` imports modules (one fresh interpreter per module, a few minutes for the whole package):
for each function-local import under the given paths it prints the third-party top-level packages
its target loads that the importing module does not load already (``-`` for none). A ``-`` import
belongs at module level (docs/architecture.md, "Import rules").

Module-level edges are the imports at a module's top level (``if TYPE_CHECKING:`` blocks left
out); a cycle is a strongly connected component of more than one module (Tarjan). Importing a
package runs its ``__init__``, so ``a.b.c`` also depends on ``a.b``. The "hidden" cycles count
function-local imports as edges too: the cycles such imports may be dodging.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "meshmimic_envs"


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def imports(mods: dict[str, Path]) -> tuple[dict[str, set[str]], dict[str, set[str]], list]:
    """Module-level edges, all edges (function-local included), and the local imports."""
    top: dict[str, set[str]] = {m: set() for m in mods}
    every: dict[str, set[str]] = {m: set() for m in mods}
    local = []

    def targets(mod, is_pkg, node):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            base = _resolve(mod, is_pkg, node)
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
        out = set()
        for n in names:
            while n and n not in mods:
                n = n.rpartition(".")[0]
            if n and n.startswith(PACKAGE):
                out.add(n)
                parent = n.rpartition(".")[0]
                while parent:  # importing a.b.c runs a/__init__ and a/b/__init__
                    out.add(parent)
                    parent = parent.rpartition(".")[0]
        out.discard(mod)
        return out

    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        is_pkg = path.name == "__init__.py"

        def visit(node, depth_fn: bool, mod=mod, is_pkg=is_pkg, path=path):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.If) and _is_type_checking(child):
                    continue
                if isinstance(child, ast.Import | ast.ImportFrom):
                    t = targets(mod, is_pkg, child)
                    every[mod] |= t
                    if depth_fn:
                        if t:
                            local.append((f"{path.relative_to(ROOT)}:{child.lineno}", sorted(t)))
                    else:
                        top[mod] |= t
                inner = depth_fn or isinstance(
                    child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
                )
                visit(child, inner)

        visit(tree, False)
    return top, every, local


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out = {}, {}, [], set(), []
    sys.setrecursionlimit(10000)

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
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
            strong(v)
    return out


def _without_packages(graph: dict[str, set[str]], mods: dict[str, Path]) -> dict[str, set[str]]:
    """Edges between modules, a package's ``__init__`` re-exports left out (a package importing
    its own submodules is not a cycle a maintainer trips on)."""
    return {
        m: {t for t in ts if not (mods[m].name == "__init__.py" and t.startswith(m + "."))}
        for m, ts in graph.items()
    }


def _loaded(module: str, cache: dict[str, set[str] | None]) -> set[str] | None:
    """The names in ``sys.modules`` after importing ``module`` in a fresh interpreter."""
    if module not in cache:
        code = (
            "import importlib, json, sys; importlib.import_module(sys.argv[1]); "
            "print(json.dumps(sorted(sys.modules)))"
        )
        run = subprocess.run(
            [sys.executable, "-c", code, module], capture_output=True, text=True, cwd=ROOT
        )
        cache[module] = set(json.loads(run.stdout)) if run.returncode == 0 else None
    return cache[module]


def cost(mods: dict[str, Path], local: list, paths: list[str]) -> None:
    """Print, for each function-local import under ``paths``, the third-party packages it adds."""
    by_path = {str(p.relative_to(ROOT)): m for m, p in mods.items()}
    cache: dict[str, set[str] | None] = {}
    for where, targets in local:
        file = where.rsplit(":", 1)[0]
        if paths and not any(file.startswith(p) for p in paths):
            continue
        base = _loaded(by_path[file], cache)
        added: set[str] = set()
        for t in targets:
            got = _loaded(t, cache)
            if got is None or base is None:
                added.add("(import failed)")
                continue
            added |= {n.split(".")[0] for n in got - base if not n.startswith((PACKAGE, "_"))}
        names = ", ".join(t.removeprefix(PACKAGE + ".") for t in targets if t != PACKAGE)
        print(f"{where} {names or PACKAGE}: adds {' '.join(sorted(added)) or '-'}", flush=True)


def main() -> None:
    mods = modules()
    top, every, local = imports(mods)
    top_cycles = cycles(_without_packages(top, mods))
    hidden = cycles(_without_packages(every, mods))
    print(f"{len(mods)} modules; {len(local)} function-local internal imports")
    print(f"module-level import cycles: {len(top_cycles)}")
    for c in top_cycles:
        print("  ", " <-> ".join(c))
    print(f"cycles counting function-local imports too: {len(hidden)}")
    for c in hidden:
        print("  ", " <-> ".join(c) if len(c) < 8 else f"{len(c)} modules: {', '.join(c[:8])}, ...")
    if "--local" in sys.argv:
        for where, t in local:
            print(where, ", ".join(t))
    if "--cost" in sys.argv:
        cost(mods, local, [a for a in sys.argv[1:] if not a.startswith("--")])


if __name__ == "__main__":
    main()
