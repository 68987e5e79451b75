"""The shape of the package: imports flow one way, no CLI code in the domain packages, files stay small."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "dkmpc"
#: The layers, lowest first: a module may import its own layer and the ones before it, never a later one.
LAYERS = (
    ("version", "state", "errors", "fileio", "tensor_files", "progress", "workers", "machine"),
    ("plant",),
    ("data",),
    ("koopman",),
    ("control",),
    ("sim",),
    ("export",),  # the C controller: from control and sim, never from the experiments
    ("plots",),
    ("experiments",),
    ("cli",),
    ("api", "__init__"),  # the facade: the few names a script needs, from every layer (loaded when asked for)
)
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}
MAX_LINES = 450


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        yield path, rel.parts[0].removesuffix(".py")


def _imports(path: Path):
    """Every ``dkmpc.<top>`` imported anywhere in the file, function-level imports included."""
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "dkmpc" and len(parts) > 1:
                yield node.lineno, parts[1]


def test_every_module_belongs_to_a_layer():
    unknown = sorted({top for _, top in _modules() if top not in RANK})
    assert not unknown, f"modules outside the layering: {unknown}"


def test_imports_flow_one_way():
    bad = []
    for path, top in _modules():
        for line, imported in _imports(path):
            if imported in RANK and RANK[imported] > RANK[top]:
                bad.append(f"{path.relative_to(SRC)}:{line} ({top}) imports {imported}")
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_layering_check_catches_a_back_import(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("def f():\n    from dkmpc.plots import data_plots\n")
    assert ("plots" in [m for _, m in _imports(bad)]) and RANK["plots"] > RANK["data"]


def test_argparse_only_in_the_cli():
    offenders = [
        str(path.relative_to(SRC))
        for path, top in _modules()
        if top != "cli" and ("import argparse" in path.read_text() or path.name == "commands.py")
    ]
    assert not offenders, f"CLI code outside dkmpc.cli: {offenders}"


@pytest.mark.parametrize("path", [p for p, _ in _modules()], ids=lambda p: str(p.relative_to(SRC)))
def test_no_source_file_is_too_long(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(SRC)} has {n} lines; keep files under {MAX_LINES}"


#: Reads of another object's private attributes that stay, with the reason (issue 25 asks for none between
#: the project's own objects): RotorPy's derivative and state packing have no public form; ``fileio``'s
#: module functions keep its own run folders; ``os._exit`` is the standard library's way out of a child.
PRIVATE_READS_ALLOWED = {
    "plant/rotorpy_plant.py": {"veh._s_dot_fn", "Multirotor._pack_state", "Multirotor._unpack_state"},
    "fileio.py": {"folder._lock", "folder._read_manifest", "run._cleared", "run._save", "run._mine", "run._clear"}
    | {"f._rel"},
    "workers.py": {"os._exit"},
}


def _private_reads(source: str) -> set[str]:
    """``obj._name`` attribute reads in ``source`` whose object is not ``self`` or ``cls`` (dunders aside)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        private = isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
        if private and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
            found.add(ast.unparse(node))
    return found


def test_no_object_reads_another_objects_private_attributes():
    bad = []
    for path, _ in _modules():
        rel = str(path.relative_to(SRC))
        extra = _private_reads(path.read_text()) - PRIVATE_READS_ALLOWED.get(rel, set())
        bad += [f"{rel}: {r}" for r in sorted(extra)]
    assert not bad, "reads of another object's private attributes:\n" + "\n".join(bad)


def test_private_read_check_catches_one():
    assert _private_reads("def f(mpc):\n    return mpc._lean.K, self._ok, obj.__class__\n") == {"mpc._lean"}
