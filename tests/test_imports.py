"""The report package's layers only import downwards, and jaxtrail.figures imports none of it.

Read from the sources with ``ast`` (every ``import`` and ``from ... import``, inside
functions too), so a lazy import inside a function counts like one at the top.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "jaxtrail"

# Lower ranks are imported by higher ones, never the other way; modules of one rank do
# not import each other (no section reads another section's module).
RANKS = {
    "jaxtrail.report.format": 0,
    "jaxtrail.report.inputs": 0,
    "jaxtrail.report.context": 1,
    "jaxtrail.report.intervals": 1.5,  # the location-bootstrap intervals the sections share
    "jaxtrail.report.sections": 2,  # the package and each section module
    "jaxtrail.report.build": 3,
    "jaxtrail.report.write": 4,
    "jaxtrail.report.experiment": 5,
    "jaxtrail.report": 6,
}
# Only the modules that write files may draw (jaxtrail.figures pulls in matplotlib).
MAY_IMPORT_FIGURES = {"jaxtrail.report.write", "jaxtrail.report.experiment"}
# The report is read by the pipeline and the CLI, never the other way round.
NEVER_IMPORTED = ("jaxtrail.pipeline", "jaxtrail.cli")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(name: str) -> bool:
    base = PACKAGE_ROOT.parent.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _dynamic_import(node: ast.Call) -> str | None:
    """The module an ``importlib.import_module(...)`` / ``import_module(...)`` /
    ``__import__(...)`` call names: its string, or of an f-string the package its constant
    head names (``f"jaxtrail.stages.{name}"`` counts as an import of ``jaxtrail.stages``)."""
    func = node.func
    called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    if called not in ("import_module", "__import__") or not node.args:
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    if isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
        head = str(arg.values[0].value)
        return head.rstrip(".") if head.endswith(".") else head.rpartition(".")[0] or None
    return None


def imported_modules(source: str, name: str, is_package: bool) -> set[str]:
    """The ``jaxtrail`` modules that ``source`` (module ``name``) imports, ``importlib`` calls included."""
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            dynamic = _dynamic_import(node)
            if dynamic:
                found.add(dynamic)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module
            for alias in node.names:
                candidate = f"{origin}.{alias.name}"
                found.add(candidate if is_module(candidate) else origin)
    return {m for m in found if m == "jaxtrail" or m.startswith("jaxtrail.")}


def rank(name: str) -> int | None:
    for prefix in sorted(RANKS, key=len, reverse=True):
        if name == prefix or name.startswith(prefix + "."):
            return RANKS[prefix]
    return None


def layer_violations(name: str, imports: set[str]) -> list[str]:
    own = rank(name)
    out = []
    for target in sorted(imports):
        if target == name:
            continue
        if target == "jaxtrail.figures" and name not in MAY_IMPORT_FIGURES:
            out.append(f"{name} imports jaxtrail.figures")
        if any(target == n or target.startswith(n + ".") for n in NEVER_IMPORTED):
            out.append(f"{name} imports {target}")
        other = rank(target)
        if other is not None and other >= own:
            out.append(f"{name} (layer {own}) imports {target} (layer {other})")
    return out


def report_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((PACKAGE_ROOT / "report").rglob("*.py"))}


def test_every_report_module_has_a_layer():
    modules = report_modules()
    assert "jaxtrail.report.sections.table3" in modules and "jaxtrail.report.build" in modules
    assert not [m for m in modules if rank(m) is None]


def test_report_layers_only_point_down():
    problems = []
    for name, path in report_modules().items():
        problems += layer_violations(name, imported_modules(path.read_text(), name, path.name == "__init__.py"))
    assert not problems, "\n".join(problems)


def test_figures_imports_no_report():
    imports = imported_modules((PACKAGE_ROOT / "figures.py").read_text(), "jaxtrail.figures", False)
    assert "jaxtrail.io" in imports  # the walk sees figures' own imports
    assert not [m for m in imports if m == "jaxtrail.report" or m.startswith("jaxtrail.report.")]


@pytest.mark.parametrize("name, source, expected", [
    ("jaxtrail.report.sections.table3", "from jaxtrail.report import build", "layer 3"),
    ("jaxtrail.report.sections.table3", "def f():\n    from jaxtrail.report.sections import samples", "layer 2"),
    ("jaxtrail.report.sections.table3", "from .. import write", "layer 4"),
    ("jaxtrail.report.format", "from jaxtrail import figures", "imports jaxtrail.figures"),
    ("jaxtrail.report.build", "import jaxtrail.cli.analyze", "imports jaxtrail.cli.analyze"),
])
def test_the_check_sees_upward_imports(name, source, expected):
    problems = layer_violations(name, imported_modules(source, name, False))
    assert any(expected in p for p in problems), problems


def test_report_imports_without_matplotlib():
    code = "import sys, jaxtrail.report; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


# The whole package: kernels at the bottom, then stages, the pipeline, the command line.
ABOVE_KERNELS = ("jaxtrail.configs", "jaxtrail.stages", "jaxtrail.estimate", "jaxtrail.pipeline", "jaxtrail.cli",
                 "jaxtrail.report", "jaxtrail.__main__")
LAYER_RULES = {
    # module prefix: prefixes it must never import
    "jaxtrail.configs": ("jaxtrail.stages", "jaxtrail.pipeline", "jaxtrail.cli", "jaxtrail.report"),
    "jaxtrail.stages": ("jaxtrail.pipeline", "jaxtrail.cli"),
    "jaxtrail.estimate": ("jaxtrail.pipeline", "jaxtrail.cli"),  # beside the stages: a run config, their calls
    "jaxtrail.pipeline": ("jaxtrail.cli",),
    "jaxtrail.report": ("jaxtrail.stages", "jaxtrail.pipeline", "jaxtrail.cli"),
}


def package_imports() -> dict[str, set[str]]:
    graph = {}
    for path in sorted(PACKAGE_ROOT.rglob("*.py")):
        name = module_name(path)
        graph[name] = imported_modules(path.read_text(), name, path.name == "__init__.py") - {"jaxtrail", name}
    return graph


def _under(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def package_violations(graph: dict[str, set[str]]) -> list[str]:
    """Every import of ``graph`` (module -> the jaxtrail modules it imports) that breaks
    :data:`LAYER_RULES`, or a kernel's import of anything in :data:`ABOVE_KERNELS`."""
    problems = []
    for name, imports in graph.items():
        if name == "jaxtrail":
            continue  # the package's lazy re-exports
        rules = next((v for k, v in LAYER_RULES.items() if _under(name, (k,))), None)
        forbidden = rules if rules is not None else (() if _under(name, ABOVE_KERNELS) else ABOVE_KERNELS)
        problems += [f"{name} imports {t}" for t in sorted(imports) if _under(t, forbidden)]
    return problems


def test_kernels_stages_pipeline_cli_only_point_down():
    problems = package_violations(package_imports())
    assert not problems, "\n".join(problems)


def test_the_walk_follows_importlib():
    source = ("import importlib\n"
              "def f(name):\n"
              "    importlib.import_module(f'jaxtrail.stages.{name}')\n"
              "    importlib.import_module('jaxtrail.cli.drive')\n"
              "    __import__('jaxtrail.report')\n")
    assert imported_modules(source, "jaxtrail.pipeline", False) == {"jaxtrail.stages", "jaxtrail.cli.drive",
                                                                   "jaxtrail.report"}
    # The pipeline's stage table is found: it imports the stages through importlib.
    assert "jaxtrail.stages" in package_imports()["jaxtrail.pipeline"]


# One planted violation per rule: the module, what it imports, and the rule it breaks.
PLANTED = [
    ("jaxtrail.configs", "from jaxtrail.stages import fuse"),  # configs is a schema: no stage
    ("jaxtrail.configs", "from jaxtrail import pipeline"),
    ("jaxtrail.configs", "import jaxtrail.cli"),
    ("jaxtrail.configs", "from jaxtrail.report import build"),
    ("jaxtrail.stages.fuse", "from jaxtrail import pipeline"),  # stages never import the pipeline
    ("jaxtrail.stages.fuse", "def f():\n    import importlib\n    importlib.import_module('jaxtrail.cli.fuse')"),
    ("jaxtrail.estimate", "from jaxtrail.pipeline import STAGES"),
    ("jaxtrail.pipeline", "from jaxtrail.cli import reproduce"),
    ("jaxtrail.report.build", "from jaxtrail.stages import drive"),
    ("jaxtrail.report.build", "from jaxtrail import pipeline"),
    ("jaxtrail.fusion.svm", "from jaxtrail import configs"),  # a kernel imports nothing above kernels
    ("jaxtrail.world.render", "from jaxtrail.stages import data"),
    ("jaxtrail.gate", "def f():\n    from jaxtrail.report import write"),
]


@pytest.mark.parametrize("name, source", PLANTED)
def test_a_planted_violation_is_found(name, source):
    graph = {name: imported_modules(source, name, False) - {name}}
    assert package_violations(graph), (name, source, graph)


def test_every_rule_has_a_planted_violation():
    planted = {name for name, _ in PLANTED}
    assert all(any(_under(n, (rule,)) for n in planted) for rule in LAYER_RULES)
    assert any(not _under(n, ABOVE_KERNELS) for n in planted)  # the kernels' rule too


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for target in sorted(edges.get(node, ())):
            if state.get(target) == "open":
                cycles.append(stack[stack.index(target):] + [target])
            elif target not in state:
                visit(target, stack + [target])
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    return cycles


def test_the_cycle_check_finds_a_cycle():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []
    # A submodule importing its package, whose __init__ imports the submodule, is a cycle too.
    assert find_cycles(cycle_edges({"p": {"p.m"}, "p.m": {"p"}})) == [["p", "p.m", "p"]]


def cycle_edges(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The edges the cycle check walks: every import between the package's modules, a
    submodule's import of its own package included (only the root ``jaxtrail``, whose lazy
    re-exports name every module, is left out)."""
    return {n: {t for t in ts if t in graph and t != "jaxtrail"} for n, ts in graph.items() if n != "jaxtrail"}


def test_no_import_cycles():
    graph = package_imports()
    edges = cycle_edges(graph)
    assert sum(len(v) for v in edges.values()) > 50  # the walk sees the package's imports
    cycles = find_cycles(edges)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_every_lazy_submodule_of_the_package_exists():
    import jaxtrail

    missing = [name for name in jaxtrail._SUBMODULES if not (PACKAGE_ROOT / name).with_suffix(".py").is_file()
               and not (PACKAGE_ROOT / name / "__init__.py").is_file()]
    assert not missing, f"jaxtrail._SUBMODULES names no module: {missing}"
