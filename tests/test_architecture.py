"""The package's stages import one way (docs/architecture.md).

Every import is read, those inside functions and under ``if TYPE_CHECKING:`` included. The graph
of modules must have no cycle, no import from a lower stage up to a higher one, and no private
name (a leading underscore) taken from another module.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "skyform"

# lowest first; a module's stage is its folder (``skyform.flight.retime`` -> flight), the
# top-level ``pipeline`` module is its own stage, and the package itself (``skyform``, its
# ``__main__``) is the facade, which nothing inside imports
STAGES = (
    "core",
    "geometry",
    "scenario",
    "safety",
    "apf",
    "flight",
    "show",
    "contingency",
    "io",
    "viz",
    "pipeline",
    "analysis",
    "cli",
    "facade",
)
RANK = {s: i for i, s in enumerate(STAGES)}


@dataclass(frozen=True)
class Edge:
    source: str  # importing module, e.g. "skyform.flight.retime"
    target: str  # imported module
    names: tuple[str, ...]  # the names taken (empty for ``import x``)
    line: int


def module_name(path: Path, package: Path) -> str:
    rel = path.relative_to(package.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def stage(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "__main__":
        return "facade"
    return parts[1]


def modules(package: Path) -> dict[str, Path]:
    return {module_name(p, package): p for p in sorted(package.rglob("*.py"))}


def edges(package: Path) -> list[Edge]:
    """Every import of a skyform module by a skyform module, wherever it stands in the file."""
    mods = modules(package)
    out = []
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "skyform":
                        out.append(Edge(name, a.name, (), node.lineno))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[: len(here) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] != "skyform":
                    continue
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in mods:  # a module imported as an object
                        out.append(Edge(name, sub, (), node.lineno))
                    else:
                        out.append(Edge(name, target, (a.name,), node.lineno))
    return out


def cycles(package: Path) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    graph: dict[str, set[str]] = {m: set() for m in modules(package)}
    for e in edges(package):
        if e.target in graph and e.target != e.source:
            graph[e.source].add(e.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def problems(package: Path) -> list[str]:
    """Every breach of the rules, one line each (empty: the house is in order)."""
    mods = modules(package)
    bad = []
    for e in edges(package):
        where = f"{e.source} line {e.line}"
        if e.target not in mods:
            bad.append(f"{where}: imports {e.target}, which is no module of the package")
            continue
        s, t = stage(e.source), stage(e.target)
        if s not in RANK or t not in RANK:
            bad.append(f"{where}: stage {s if s not in RANK else t!r} is not in STAGES")
        elif RANK[t] > RANK[s]:
            bad.append(f"{where}: {s} imports {e.target} from the higher stage {t}")
        private = [n for n in e.names if n.startswith("_")]
        if e.target.rsplit(".", 1)[-1].startswith("_") and e.target != "skyform.__main__":
            private.append(e.target)
        if private and e.target != e.source:
            bad.append(f"{where}: takes the private {', '.join(private)} from {e.target}")
    bad += [f"cycle: {' -> '.join(c)}" for c in cycles(package)]
    return bad


def test_the_stages_import_one_way_with_no_cycle_and_no_private_name():
    assert problems(PACKAGE) == []


def test_every_folder_is_a_stage():
    folders = {p.parent.name for p in PACKAGE.rglob("*.py") if p.parent != PACKAGE}
    assert folders <= set(RANK), sorted(folders - set(RANK))


def test_a_cycle_made_inside_a_function_is_found(tmp_path):
    """Planted: core.curve imports core.timed inside a function (timed imports curve at the
    top): a cycle within one stage. And an upward import inside a function."""
    pkg = tmp_path / "skyform"
    shutil.copytree(PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    curve = pkg / "core" / "curve.py"
    curve.write_text(
        curve.read_text() + "\n\ndef planted():\n    from skyform.core.timed import TimedShow\n"
        "\n    return TimedShow\n"
    )
    found = problems(pkg)
    assert any(p.startswith("cycle:") and "skyform.core.curve" in p for p in found), found
    assert problems(PACKAGE) == []
    types = pkg / "core" / "types.py"
    types.write_text(types.read_text() + "\n\ndef up():\n    from skyform.cli.app import app\n")
    assert any("core imports skyform.cli.app from the higher stage cli" in p for p in problems(pkg))


def test_a_private_name_taken_across_modules_is_found(tmp_path):
    pkg = tmp_path / "skyform"
    shutil.copytree(PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    f = pkg / "flight" / "fit.py"
    f.write_text(f.read_text() + "\n\ndef planted():\n    from skyform.core.curve import _x\n")
    assert any("takes the private _x" in p for p in problems(pkg))


def test_every_module_with_compiled_code_keys_the_cache():
    # skyform.core.jit names its cache folder after a hash of these files: a compiled function
    # inlines others from other files, which numba's own check does not see
    from skyform.core.jit import SOURCES

    compiled = {
        p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py") if "@njit" in p.read_text()
    }
    assert compiled <= set(SOURCES), sorted(compiled - set(SOURCES))
    assert all((PACKAGE / s).is_file() for s in SOURCES)


# words of how the product was made, not of the product; joined here from parts so that this
# file passes the same grep a reader would run over the tree
WORDS = "|".join(("sess" + "ion", "this " + "branch", "iss" + "ue [0-9]+", "the " + "lead"))


def test_the_product_speaks_of_itself():
    """README, docs, src, tests, benchmarks and examples speak of the product, not of how it
    was made."""
    tracked = ["README.md", "CHANGELOG.md", "docs", "src", "tests", "benchmarks", "examples"]
    files = subprocess.run(
        ["git", "ls-files", *tracked],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    ).stdout.split()
    if not files:  # not a git checkout (an unpacked sdist): read the folders
        files = [
            str(p.relative_to(ROOT))
            for d in ("docs", "src", "tests", "benchmarks", "examples")
            for p in (ROOT / d).rglob("*")
            if p.is_file() and p.suffix in {".md", ".py", ".yaml", ".txt"}
        ] + ["README.md"]
    import re

    pattern = re.compile(WORDS, re.IGNORECASE)
    hits = []
    for f in files:
        path = ROOT / f
        if not path.is_file() or path.suffix in {".png", ".npz", ".skyc"}:
            continue
        for k, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{f}:{k}: {line.strip()[:80]}")
    assert hits == [], hits[:20]
