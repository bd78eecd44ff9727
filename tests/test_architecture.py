"""The package's layers import downward only (docs/architecture.md)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "skyform"

# docs/architecture.md, "Layers"; a module not listed here counts as io (layer 4)
LAYERS = {
    "model": ["types", "params", "records", "formation", "curve", "atomic", "_jit"],
    "geometry": ["obstacles", "neighbours", "scenario"],
    "apf": ["kernels", "field", "minima", "subgoal", "separation"],
    "flight": ["stepper", "planner", "metrics", "timing", "corridor", "elastic", "fit", "suites"],
    "io": ["results", "safety", "export", "compare", "viz"],
    "cli": ["cli", "cli_options", "console", "catalog", "__main__", "__init__"],
}
LEVEL = {m: i for i, (_, mods) in enumerate(LAYERS.items()) for m in mods}
IO = list(LAYERS).index("io")


def level(module: str) -> int:
    return LEVEL.get(module.split(".")[0], IO)


def imports(path: Path) -> set[str]:
    """The skyform modules ``path`` imports (relative imports), outside ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    pkg = path.relative_to(ROOT).parent.parts
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip or not isinstance(node, ast.ImportFrom) or node.level == 0:
            continue
        base = list(pkg[: len(pkg) - (node.level - 1)])
        if node.module:
            out.add(".".join([*base, *node.module.split(".")]))
        else:
            out.update(".".join([*base, a.name]) for a in node.names)
    return out


def test_imports_go_downward_only():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        mod = ".".join(rel.parts)
        if rel.parts[0] == "viz":
            mod = "viz"
        for dep in imports(path):
            if dep.split(".")[0] == mod.split(".")[0]:
                continue
            if level(dep) > level(mod):
                bad.append(f"{mod} ({level(mod)}) imports {dep} ({level(dep)})")
    assert not bad, bad


def test_the_layer_table_names_real_modules():
    names = {p.stem for p in ROOT.glob("*.py")} | {"viz"}
    assert set(LEVEL) <= names


def test_every_module_with_compiled_code_keys_the_cache():
    # skyform._jit names its cache folder after a hash of these files: a compiled function
    # inlines others from other files, which numba's own check does not see (skyform._jit)
    from skyform._jit import _SOURCES

    compiled = {p.name for p in ROOT.rglob("*.py") if "@njit" in p.read_text()}
    assert compiled <= set(_SOURCES), sorted(compiled - set(_SOURCES))
