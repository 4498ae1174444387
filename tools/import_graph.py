"""The project's import graph: which of its modules imports which (also imports inside functions), and its cycles.

    python tools/import_graph.py            # one line per module: module -> the project modules it imports
    python tools/import_graph.py --dot      # Graphviz dot text (render with `dot -Tsvg`)

Exit status 1 when there is a cycle (each is printed). tests/test_layers.py runs it.
"""
import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("pendubot", "fmu_runtime", "plant_src", "controller_src")
INSTALLED_SOURCES = "pendubot.src."   # an installed package's copy of the FMU sources (pendubot.src.plant_src)


def modules(root=ROOT):
    """{dotted module name: path} of every module in the project's packages."""
    out = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports(name, path, known):
    """The project modules `name` imports (absolute and relative, at any depth in the file)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            if target.startswith(INSTALLED_SOURCES):
                target = target[len(INSTALLED_SOURCES):]
            while target and target not in known:   # "pendubot.sweep.spec.load_sweep" -> "pendubot.sweep.spec"
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def graph(root=ROOT):
    known = modules(root)
    edges = {name: imports(name, path, known) for name, path in known.items()}
    # importing a package's submodule runs the package's __init__ first; that is not an edge of the importer
    return {name: {t for t in targets if not name.startswith(t + ".")} for name, targets in edges.items()}


def cycles(edges):
    """Every elementary cycle found by depth-first search, each once (as a list of modules, first repeated)."""
    found, seen = [], set()
    colour = {}

    def visit(node, stack):
        colour[node] = "grey"
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if colour.get(nxt) == "grey":
                cycle = stack[stack.index(nxt):] + [nxt]
                key = frozenset(cycle)
                if key not in seen:
                    seen.add(key)
                    found.append(cycle)
            elif nxt not in colour:
                visit(nxt, stack)
        stack.pop()
        colour[node] = "black"

    for node in sorted(edges):
        if node not in colour:
            visit(node, [])
    return found


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dot", action="store_true", help="print Graphviz dot text")
    args = parser.parse_args(argv)
    edges = graph()
    if args.dot:
        print("digraph imports {\n  rankdir=LR;")
        for name in sorted(edges):
            for target in sorted(edges[name]):
                print(f'  "{name}" -> "{target}";')
        print("}")
    else:
        for name in sorted(edges):
            print(f"{name} -> {', '.join(sorted(edges[name])) or '(nothing of the project)'}")
    found = cycles(edges)
    for cycle in found:
        print("cycle: " + " -> ".join(cycle), file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
