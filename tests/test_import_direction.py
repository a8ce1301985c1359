"""Imports flow one way: no module of scemos_jax imports from a folder ranked above its own.

The ranks follow the data's journey (docs/architecture.md). Function-level (lazy) imports count
too. A new top-level folder or module must be given a rank here, or the test fails.
"""

from __future__ import annotations

import ast
import pathlib

import scemos_jax

PACKAGE = pathlib.Path(scemos_jax.__file__).parent

# low -> high; names on one line share a rank and may import each other
RANKS = [
    ("errors",),
    ("io_utils", "provenance"),
    ("rotations",),
    ("skeleton",),
    ("kinematics",),
    ("body",),
    ("motion",),
    ("scene",),
    ("configs", "experiments", "workdir"),
    ("encoders",),
    ("dataset", "folder_safety"),  # folder_safety knows the dataset's files to decide what may be replaced
    ("viz",),
    ("sources",),
    ("features",),
    ("models",),
    ("train",),
    ("model_configs",),
    ("generate",),
    ("evaluate",),
    ("pipeline",),
    ("bench",),
    ("commands", "cli", "__main__"),
]
RANK = {name: i for i, names in enumerate(RANKS) for name in names}


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, dotted name) of every scemos_jax module that `source` (module `module`) imports;
    `from scemos_jax import x` gives scemos_jax.x."""
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target == "scemos_jax":
                out += [(node.lineno, f"scemos_jax.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, target))
    return sorted((line, name) for line, name in out if name.startswith("scemos_jax."))


def folder_of(dotted: str) -> str:
    return dotted.split(".")[1]


def upward_imports(source: str, module: str, is_package: bool = False) -> list[str]:
    """'module:line imports target (folder rank a < b)' for each import that climbs."""
    own = RANK[folder_of(module)]
    bad = []
    for line, target in imported_modules(source, module, is_package):
        folder = folder_of(target)
        if folder == "__version__":
            continue
        rank = RANK.get(folder)
        if rank is None:
            bad.append(f"{module}:{line} imports {target}, whose folder {folder!r} has no rank")
        elif rank > own:
            bad.append(f"{module}:{line} imports {target} ({folder} ranks above {folder_of(module)})")
    return bad


def test_every_top_level_folder_and_module_has_a_rank():
    names = {p.stem for p in PACKAGE.iterdir() if (p.suffix == ".py" and p.stem != "__init__")
             or (p.is_dir() and (p / "__init__.py").is_file())}
    assert names, PACKAGE
    assert sorted(names - set(RANK)) == [], "add these to RANKS (and docs/architecture.md)"


def test_no_module_imports_from_a_folder_above_its_own():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _module_name(path)
        if module == "scemos_jax":
            continue
        offenders += upward_imports(path.read_text(encoding="utf-8"), module, path.name == "__init__.py")
    assert not offenders, "imports that climb:\n" + "\n".join(offenders)


def test_the_check_sees_lazy_relative_and_package_imports():
    source = ("from .reader import open_dataset\n"
              "def f():\n    from scemos_jax.train import loop\n"
              "def g():\n    from scemos_jax import generate\n"
              "from ..features import cache\n")
    bad = upward_imports(source, "scemos_jax.dataset.writer")
    assert [b.split(" ")[2] for b in bad] == ["scemos_jax.train", "scemos_jax.generate", "scemos_jax.features"], bad
    assert upward_imports("from scemos_jax.motion import resample\n", "scemos_jax.dataset.validate") == []
