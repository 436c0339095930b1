"""The layers of docs/architecture.md, checked on the source: each package imports only the layers below it,
the evaluation package stays numpy-only, its modules import one way, and the top of pipelines/ holds stages only."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# package -> the first-party packages it may import (besides itself)
ALLOWED = {
    "oar_data": set(),
    "oar_samplegen": {"oar_data"},
    "oar_eval": {"oar_data"},
    "oar_model": {"oar_data"},
    "pipelines": {"oar_data", "oar_samplegen", "oar_eval", "oar_model"},
}
FIRST_PARTY = {"oar_data", "oar_samplegen", "oar_eval", "oar_model", "pipelines", "cli"}
EVAL_ORDER = ["items", "ranking", "edge", "scene", "metrics"]  # each may import only those before it


def imports(path: Path) -> set[str]:
    """Top-level module names of every import in the file (function-level imports included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}  # `from oar_eval import edge` too
    return names


def modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_packages_import_only_the_layers_below(package):
    bad = {f"{p.relative_to(ROOT)}: {name}" for p in modules(package) for name in imports(p)
           if name.split(".")[0] in FIRST_PARTY - {package} - ALLOWED[package]}
    assert not bad


def test_the_evaluation_package_needs_no_torch():
    assert not {f"{p.name}: {n}" for p in modules("oar_eval") for n in imports(p) if n.split(".")[0] == "torch"}


def test_evaluation_modules_import_one_way():
    for k, name in enumerate(EVAL_ORDER):
        used = {n.split(".")[1] for n in imports(ROOT / "oar_eval" / f"{name}.py") if n.startswith("oar_eval.")}
        used &= set(EVAL_ORDER)
        assert used <= set(EVAL_ORDER[:k]), (name, used)


@pytest.mark.parametrize("package", ["oar_data", "oar_samplegen", "oar_eval", "oar_model", "pipelines"])
def test_no_import_cycles_inside_a_package(package):
    """Function-level imports count too: a cycle hidden in a function is still a cycle."""
    graph = {}
    for p in modules(package):
        name = p.relative_to(ROOT).with_suffix("").as_posix().replace("/", ".")
        graph[name] = {n for n in imports(p) if n.startswith(package + ".")}
    state = {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if nxt not in graph:
                continue
            assert state.get(nxt) != "open", " -> ".join(path + [nxt])
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_the_top_of_pipelines_lists_stages_only():
    """A module at the top of pipelines/ is an `oar` command's work: cli.py imports it and it has ``run``. A helper
    belongs in the subpackage of its idea (docs/architecture.md)."""
    stages = {n.split(".")[1] for n in imports(ROOT / "cli.py") if n.startswith("pipelines.")}
    for p in sorted((ROOT / "pipelines").glob("*.py")):
        if p.name == "__init__.py":
            continue
        assert p.stem in stages, f"{p.relative_to(ROOT)} is not a stage of cli.py: move it into a subpackage"
        assert any(isinstance(node, ast.FunctionDef) and node.name == "run"
                   for node in ast.parse(p.read_text(encoding="utf-8")).body), p
    folders = {p.name for p in (ROOT / "pipelines").iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert folders == {"experiment", "view_js", "training", "graphs", "inputs", "reports", "common"}, folders


def test_folder_file_names_are_spelled_in_the_layout_module_only():
    """Every file name of a folder oar reads or writes (oar_data/layout.py) is a name imported from there: no other
    module of the product spells one as a string of its own (messages and docstrings aside)."""
    import oar_data.layout as layout

    names = {v for k, v in vars(layout).items() if k.isupper() and isinstance(v, str) and "." in v.strip(".")}
    spelled = []
    for p in [*(p for pkg in ("pipelines", "oar_data", "oar_model", "oar_eval") for p in modules(pkg)),
              ROOT / "cli.py"]:
        if p == ROOT / "oar_data" / "layout.py":
            continue
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and node.value in names:
                spelled.append(f"{p.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    assert names >= {"manifest.json", "last.pt", "graphs.h5", "graph.json", "metrics.json", "experiment.json"}
    assert not spelled, spelled
