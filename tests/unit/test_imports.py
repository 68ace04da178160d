"""The import rule (docs/ARCHITECTURE.md), checked on the source: every import of our own
packages, at module level or in a function, goes to the importer's layer or below it, and
nothing imports the CLI.

Layers, bottom up: 0 the message contract and its codec (`avoid.frames`, `avoid.errors`,
`avoid.wire`, `avoid.topics`); 1 the pure core (the rest of `avoid`, the simulator
`radar_driver.sim`, but for its dataset writer and threshold table); 2 the nodes
(`avoid.nodes`); 3 drivers and I/O (`radar_driver`, `radar_driver.sim.dataset`,
`radar_driver.sim.threshold_table`,
`mavlink`, `replay`); 4 the wiring and the CLI (`service`, `avoid.cli`, and `replay.replay`,
which runs the service's pipeline on a log). The most specific prefix of the table decides.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("avoid", "radar_driver", "mavlink", "replay", "service")
LAYERS = {
    "avoid.errors": 0,
    "avoid.frames": 0,
    "avoid.wire": 0,
    "avoid.topics": 0,
    "avoid": 1,
    "radar_driver.sim": 1,
    "radar_driver.sim.dataset": 3,
    "radar_driver.sim.threshold_table": 3,
    "avoid.nodes": 2,
    "avoid.multipath.tracker": 2,
    "radar_driver": 3,
    "mavlink": 3,
    "replay": 3,
    "service": 4,
    "avoid.cli": 4,
    "replay.replay": 4,
}
CLI = "avoid.cli"


def layer(module: str) -> int:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return LAYERS[".".join(parts[:n])]
    raise KeyError(module)


def _module_of(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


SOURCES = sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))
MODULES = {_module_of(p) for p in SOURCES}


def own_imports():
    """(importer, imported module, line) of every import of our modules in their source; a
    ``from a import b`` imports ``a.b`` when that is a module, else ``a``."""
    for path in SOURCES:
        module = _module_of(path)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [f"{node.module}.{a.name}" for a in node.names]
                names = [n if n in MODULES else node.module for n in names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in dict.fromkeys(names):
                if name in MODULES and name != module:
                    yield module, name, node.lineno


def test_every_module_has_a_layer():
    assert len(MODULES) > 50 and all(layer(m) in range(5) for m in MODULES)


def test_every_import_goes_to_the_same_layer_or_below_and_none_to_the_cli():
    # Given every import of our modules, at module level or in a function
    wrong = [
        f"{module}:{line} imports {target} (layer {layer(module)} -> {layer(target)})"
        for module, target, line in own_imports()
        if (target == CLI and module != CLI) or layer(target) > layer(module)
    ]
    # Then each goes down or sideways, and no one imports the CLI
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize(
    "probe, imports",
    [("avoid.wire", {"avoid.errors", "avoid.frames"}), ("replay.replay", {"service.runner"})],
)
def test_the_walk_finds_module_and_function_level_imports(probe, imports):
    # The check itself (a rule that sees no import would pass anything): avoid.wire imports
    # the contract at module level, replay.replay the runner inside a function
    assert imports <= {t for m, t, _ in own_imports() if m == probe}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of ``graph`` (module -> modules it imports) as a list of modules, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(m: str, path: list[str]) -> list[str] | None:
        state[m] = 1
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return path[path.index(n) :] + [m, n] if n in path else [m, n]
            if n not in state and (cycle := visit(n, path + [m])):
                return cycle
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m, [])):
            return cycle
    return None


def test_the_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle_even_through_function_level_imports():
    # Given the graph of every import of our modules (a function-level import still ties
    # two modules: one cannot be understood, or moved, without the other)
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, target, _ in own_imports():
        graph[module].add(target)
    # Then it has no cycle
    assert find_cycle(graph) is None


def test_every_import_inside_a_function_says_why():
    # Given every import inside a function of our packages (an optional or heavy dependency:
    # matplotlib, zenoh, pymavlink's dialects, NLOS's scipy; the pipeline after the config)
    unexplained = []
    for path in SOURCES:
        lines = path.read_text().split("\n")
        for fn in ast.walk(ast.parse("\n".join(lines), str(path))):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    own = lines[node.lineno - 1 : node.end_lineno]
                    above = lines[node.lineno - 2].strip()
                    # Then a comment on it, or on the line above it, gives the reason
                    if not any("#" in line for line in own) and not above.startswith("#"):
                        unexplained.append(f"{path.relative_to(ROOT)}:{node.lineno}: {own[0]}")
    assert not unexplained, "\n".join(unexplained)
