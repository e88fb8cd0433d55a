"""The package graph: layers, lowest first; a package imports only packages of lower layers. And the
file names stages pass each other are named once, as module constants."""

import ast
import re
from collections import defaultdict
from pathlib import Path

import pytest

import splatrl
from splatrl.pipeline import STAGES, source_files

ROOT = Path(splatrl.__file__).parent
LAYERS = [
    ("core",),  # shared math: SH basis, image PSNR, JSON, guards, stage files
    ("config",),  # YAML, the schema, the rules between plain values, typed sections
    ("design",),  # the experiment's models, capture sets and comparisons (data only)
    ("orbit", "target"),  # HCW, Sun, eclipse; the spacecraft mesh
    ("render",),  # ground-truth ray tracer, cameras, datasets
    ("gs",),  # Gaussian model, rasterizer, trainer
    ("reward",),  # PSNR grid, Sun-conditioned SH maps
    ("env",),  # Gymnasium inspection sMDPs
    ("rl", "recon", "stats"),  # sMDP PPO, rollouts, capture sets; TSDF meshes and surface metrics; seed statistics
    ("validation",),  # the one check of a whole config: the schema and every rule between values
    ("plots",),  # figures
    ("stages",),  # one module per pipeline stage
    ("pipeline",),  # registry, content keys, atomic runs
    ("record",),  # study records in the repository, recomputed by the summary stages
    ("cli",),  # the splatrl command
]
LAYER = {pkg: i for i, names in enumerate(LAYERS) for pkg in names}


def package_of(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    return rel[0].removesuffix(".py")


def import_graph() -> dict[tuple[str, str], list[str]]:
    """(importer, imported) package pairs of src/splatrl -> files where the import is written
    (function-level imports included)."""
    edges: dict[tuple[str, str], list[str]] = defaultdict(list)
    for f in ROOT.rglob("*.py"):
        if f.name == "__init__.py" and f.parent == ROOT:
            continue
        src = package_of(f)
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            for name in names:
                parts = name.split(".")
                if parts[0] == "splatrl" and len(parts) > 1 and parts[1] != src:
                    edges[(src, parts[1])].append(str(f.relative_to(ROOT)))
    return edges


def test_every_package_has_a_layer():
    found = {package_of(f) for f in ROOT.rglob("*.py") if not (f.name == "__init__.py" and f.parent == ROOT)}
    assert found == set(LAYER), f"packages without a layer: {found - set(LAYER)}; layers without a package: {set(LAYER) - found}"


def test_packages_import_only_lower_layers():
    bad = [f"{a} (layer {LAYER[a]}) imports {b} (layer {LAYER[b]}) in {sorted(set(files))}"
           for (a, b), files in import_graph().items() if LAYER[b] >= LAYER[a]]
    assert not bad, "\n".join(bad)


def test_the_package_graph_has_no_cycle():
    graph = defaultdict(set)
    for a, b in import_graph():
        graph[a].add(b)
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                pytest.fail(f"import cycle: {' -> '.join(path + [node, nxt])}")
            if nxt not in state:
                visit(nxt, path + [node])
        state[node] = 2

    for node in list(graph):
        if node not in state:
            visit(node, [])


def test_every_stage_lives_in_its_own_module():
    """Each registered stage's ``run(cfg, inputs, out)`` is defined in its own module of stages/
    (not imported from elsewhere), and every module of stages/ that defines a ``run`` is a
    registered stage (the rest, such as gs_outputs, are helpers of stages)."""
    import importlib
    import inspect

    for name, stage in STAGES.items():
        func = stage.func
        assert func.__module__ == f"splatrl.stages.{name}", (name, func.__module__)
        assert Path(inspect.getsourcefile(func)) == ROOT / "stages" / f"{name}.py", name
        assert list(inspect.signature(func).parameters)[:3] == ["cfg", "inputs", "out"], name
    with_run = {f.stem for f in (ROOT / "stages").glob("*.py") if f.stem != "__init__"
                and "run" in vars(importlib.import_module(f"splatrl.stages.{f.stem}"))}
    assert with_run == set(STAGES), f"stage modules not registered: {with_run - set(STAGES)}"


def rel_sources(stage: str) -> set[str]:
    return {str(f.relative_to(ROOT)) for f in source_files(STAGES[stage].module)}


@pytest.mark.parametrize(
    "stage, not_read",
    [
        ("coarse_gs", "reward/model.py"),  # the reward-MLP fit cannot rerun GS training
        ("coarse_gs", "plots/reward.py"),
        ("coarse_gs", "env/inspection.py"),
        ("psnr_grid", "plots/reward.py"),  # restyling a reward heatmap cannot rerun the PSNR grid
        ("psnr_grid", "stages/reward_model.py"),
        ("target", "gs/model.py"),
        ("refine", "rl/train.py"),  # refinement reads capture sets, not the policy code
        ("train_policy", "gs/train.py"),
    ],
)
def test_a_stage_key_ignores_modules_it_does_not_import(stage, not_read):
    assert not_read not in rel_sources(stage)


def test_editing_an_unimported_module_leaves_the_key(tmp_path, monkeypatch):
    """Edit reward/model.py in a copy of the package: coarse_gs's source digest stays, reward_model's changes."""
    import shutil

    from splatrl import pipeline

    copy = tmp_path / "splatrl"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("*.so", "__pycache__"))
    before = {s: pipeline.source_digest(STAGES[s].module, copy) for s in ("coarse_gs", "reward_model", "psnr_grid")}
    pipeline.source_files.cache_clear()
    (copy / "reward" / "model.py").write_text((copy / "reward" / "model.py").read_text() + "\n# edited\n")
    (copy / "plots" / "reward.py").write_text((copy / "plots" / "reward.py").read_text() + "\n# edited\n")
    after = {s: pipeline.source_digest(STAGES[s].module, copy) for s in before}
    pipeline.source_files.cache_clear()
    assert after["coarse_gs"] == before["coarse_gs"]
    assert after["psnr_grid"] == before["psnr_grid"]
    assert after["reward_model"] != before["reward_model"]


def private_crossings(source: str) -> list[str]:
    """Private names (``_x``, not dunders) of another splatrl module that ``source`` imports
    (``from splatrl.a import _x``) or reads through an imported name (``mod._x``, ``Cls._x``)."""
    tree = ast.parse(source)
    imported: set[str] = set()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "splatrl":
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    found.append(f"line {node.lineno}: from {node.module} import {a.name}")
                imported.add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            imported.update(a.asname or a.name.split(".")[0] for a in node.names if a.name.split(".")[0] == "splatrl")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            root = node.value
            while isinstance(root, ast.Attribute):
                root = root.value
            if isinstance(root, ast.Name) and root.id in imported:
                found.append(f"line {node.lineno}: {ast.unparse(node)}")
    return found


@pytest.mark.parametrize("snippet, hits", [
    ("from splatrl.gs.raster import _lib, rasterize", 1),
    ("from splatrl.gs import raster\nraster._threads()", 1),
    ("import splatrl.gs.raster\nsplatrl.gs.raster._lib()", 1),
    ("from splatrl.gs.train import Densifier\nDensifier._reset_stats", 1),
    ("from splatrl.gs import native\nnative.lib(); self._x; native.__name__", 0),
])
def test_private_crossings_finds_both_forms(snippet, hits):
    assert len(private_crossings(snippet)) == hits


def test_no_module_reaches_into_another_modules_private_names():
    """A module uses the public names of the others (e.g. splatrl.gs.native for the C library)."""
    bad = [f"{f.relative_to(ROOT)} {hit}" for f in sorted(ROOT.rglob("*.py")) for hit in private_crossings(f.read_text())]
    assert not bad, "\n".join(bad)


FILE_NAME = re.compile(r"^[\w-][\w.-]*\.(csv|json|npz|npy|md|ply|glb|zip|pt|pkl)$")


def file_name_literals(path: Path) -> list[tuple[int, str]]:
    """(line, string) of every string constant of ``path`` that is a stage file's name, except the
    value of a module-level constant (``NAME = "x.csv"``, where a file name is defined)."""
    tree = ast.parse(path.read_text(), str(path))
    defined = {id(node.value) for node in tree.body if isinstance(node, (ast.Assign, ast.AnnAssign))
               and isinstance(node.value, ast.Constant)}  # fmt: skip
    return [(node.lineno, node.value) for node in ast.walk(tree) if isinstance(node, ast.Constant)
            and isinstance(node.value, str) and FILE_NAME.match(node.value) and id(node) not in defined]  # fmt: skip


def test_stage_file_names_are_read_through_their_constants():
    """A file one stage writes and another reads is named once, beside its writer (or in
    splatrl.core.stagefiles); code elsewhere uses the constant, never the literal."""
    found = [f"{f.relative_to(ROOT)}:{line}: {value!r}" for f in sorted(ROOT.rglob("*.py"))
             for line, value in file_name_literals(f)]  # fmt: skip
    assert not found, "\n".join(found)


def test_the_file_name_check_finds_a_literal(tmp_path):
    f = tmp_path / "m.py"
    f.write_text('NAME = "metrics.json"\n\ndef read(d):\n    return d / "metrics.json", d / NAME, "a.png"\n')
    assert file_name_literals(f) == [(4, "metrics.json")]
