"""Exported weights: a pipeline workdir's trained models as a small folder that generation and
evaluation read without the workdir (docs/generation.md, "Pretrained weights").

Layout of an exported folder DIR (`scemos export-weights`):

    DIR/<model>.safetensors   the model's variables ({"params", other collections}), flattened with
                              "/"-joined keys ("params/encoder/Conv_0/kernel"); floats in the
                              export's dtype, integer and bool leaves as trained
    DIR/<model>.json          {"model", "task", "config" (its config.json), "checkpoint" {"which",
                              "step", "digest"}, "dtype", "dataset" {"root", "identity"}, ...};
                              the tokenizer's also "code_motion" (K x 3, goal steering's table)
    DIR/stats.npz             the normalisation statistics (a copy of W/stats.npz)
    DIR/pipeline.json         the pipeline config (its evaluate / generate settings)
    DIR/a1/...                the same for the A1 baseline (tokenizer, planner, refiner, stats.npz)
    DIR/weights.json          the manifest: every file with its bytes and SHA-256, the command, the commit

<model> is tokenizer, planner, refiner or evaluator. Readers check each file's SHA-256 against the
manifest before using it, and refuse a mismatch in one line naming the file.
"""

from __future__ import annotations

import hashlib
import json
import pathlib

import numpy as np

from scemos_jax import workdir as layout
from scemos_jax.errors import DataError, ScemosError
from scemos_jax.train.variables_io import decode_variables, encode_variables

FORMAT = "scemos-weights"
VERSION = 1
MANIFEST = "weights.json"
PIPELINE = "pipeline.json"
A1 = "a1"  # the baseline's subfolder
MODELS = layout.MODELS
A1_MODELS = (layout.TOKENIZER, layout.PLANNER, layout.REFINER)
DTYPES = ("float16", "bfloat16", "float32")
MAX_MB = 30.0  # the release ships in the repository: keep it small


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# -------------------------------------------------------------------------------------- export


def _models(workdir: pathlib.Path, with_a1: bool) -> list[tuple[str, pathlib.Path]]:
    """(name in the export, train workdir) of every model to export; DataError when one is missing."""
    wanted = [(name, workdir / name) for name in MODELS]
    if with_a1:
        a1 = layout.baseline_dir(workdir)
        wanted += [(f"{A1}/{name}", a1 / name) for name in A1_MODELS]
    missing = [str(p) for _, p in wanted if not p.is_dir()]
    if missing:
        raise DataError(f"{workdir}: not a complete pipeline workdir; missing {', '.join(missing)}"
                        + (" (drop --a1 to export without the baseline)" if with_a1 else ""))
    return wanted


def _dataset(config) -> dict:
    """{"root", "identity"} of the dataset a model trained on, its identity (data.cache.dataset_identity)
    as found at export (None when the dataset is not on this machine)."""
    from scemos_jax.features.cache import dataset_identity

    root = str(config.data.get("root", "") or "")
    try:
        identity = dataset_identity(root) if root else None
    except DataError:
        identity = None
    return {"root": root, "identity": identity}


def _goal_mean(config) -> list | None:
    """The planner's train-split mean goal (evaluation's chance level), for a planner with a goal."""
    if not bool(config.model.get("goal_input", False)):
        return None
    from scemos_jax.train.task_planner import train_goal_mean

    return [float(v) for v in train_goal_mean(config)]


def _code_motion(train_dir: pathlib.Path, which: str, config) -> list | None:
    """The tokenizer's goal-steering table (generate/steering.py) from its tokens, rounded to 0.1 mm
    and 0.0001 rad, or None when the workdir has no tokens for that checkpoint."""
    from scemos_jax.generate.load import workdir_code_motion
    from scemos_jax.motion.normalize import load_stats

    table = workdir_code_motion(train_dir, which, load_stats(train_dir.parent / layout.STATS), config)
    return None if table is None else np.round(table.astype(np.float64), 4).tolist()


def export_payload(workdir, *, which: str = "latest", dtype: str = "float16", with_a1: bool = False,
                   a1_from=None) -> dict:
    """{relative path: bytes} of the export of pipeline workdir W (layout above), without the
    manifest. Each model is read through train.checkpoint.restore_model. `a1_from`: an earlier
    export (an `Export`) whose A1 baseline is carried over as it is (`a1_files`) instead of W's."""
    from scemos_jax import configs
    from scemos_jax.train.checkpoint import checkpoint_identity, restore_model

    if dtype not in DTYPES:
        raise ScemosError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
    w = pathlib.Path(workdir).resolve()
    if not (w / layout.CONFIG).is_file():
        raise DataError(f"{w / layout.CONFIG}: missing (not a pipeline workdir; run `scemos pipeline` first)")
    files: dict[str, bytes] = {}
    for name, train_dir in _models(w, with_a1):
        step, digest = checkpoint_identity(train_dir, which)
        config, variables = restore_model(train_dir, expected_task=name.split("/")[-1],
                                          step=step, which=which)
        files[f"{name}.safetensors"] = encode_variables(variables, dtype)
        info = {"model": name, "task": str(config.task), "config": json.loads(configs.config_to_json(config)),
                "checkpoint": {"which": which, "step": int(step), "digest": digest}, "dtype": dtype,
                "dataset": _dataset(config)}
        if info["task"] == "planner":
            info["train_goal_mean"] = _goal_mean(config)
        if info["task"] == layout.TOKENIZER:
            info["code_motion"] = _code_motion(train_dir, which, config)
        files[f"{name}.json"] = (json.dumps(info, indent=1, sort_keys=True) + "\n").encode()
    stats = [(layout.STATS, w / layout.STATS)] + ([(f"{A1}/{layout.STATS}", layout.baseline_dir(w) / layout.STATS)]
                                                 if with_a1 else [])
    for rel, path in stats:
        if not path.is_file():
            raise DataError(f"{path}: missing (the normalisation statistics generation needs)")
        files[rel] = path.read_bytes()
    files[PIPELINE] = (w / layout.CONFIG).read_bytes()
    if a1_from is not None:
        files.update(a1_files(a1_from, json.loads(files[f"{layout.TOKENIZER}.json"])["dataset"]))
    return files


def a1_files(source: "Export", dataset: dict) -> dict:
    """{relative path: bytes} of the A1 baseline of the export `source`, each file checked against its
    manifest: a baseline kept across a release whose main models changed. Refused when that export
    has no A1, or when its A1 trained on another dataset than `dataset` ({"root", "identity"})."""
    rels = sorted(rel for rel in source.info.get("files", {}) if rel.startswith(f"{A1}/"))
    if f"{A1}/{layout.PLANNER}.json" not in rels:
        raise DataError(f"{source.folder / MANIFEST}: lists no A1 baseline ({A1}/...) to carry over")
    theirs = json.loads(source.read(f"{A1}/{layout.TOKENIZER}.json")).get("dataset", {})
    if theirs.get("identity") != dataset.get("identity"):
        raise DataError(f"{source.folder / A1}: trained on dataset {theirs.get('root')!r} (identity "
                        f"{theirs.get('identity')}), the workdir's models on {dataset.get('root')!r} "
                        f"(identity {dataset.get('identity')}); a baseline compares only on the same data")
    return {rel: source.read(rel) for rel in rels}


def manifest(files: dict[str, bytes], *, workdir, which: str, dtype: str, command: str, a1_from=None) -> dict:
    """weights.json of an export: `command` the command line that made it; with `a1_from` (the
    `Export` its A1 came from) also "a1_source", where that A1 was first exported."""
    from scemos_jax.provenance import git_commit

    info = {"format": FORMAT, "version": VERSION, "dtype": dtype, "checkpoint": which,
            "workdir": str(pathlib.Path(workdir).resolve()), "a1": f"{A1}/{layout.PLANNER}.json" in files,
            "files": {rel: {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
                      for rel, data in sorted(files.items())},
            "total_bytes": sum(len(d) for d in files.values()),
            "command": command, "commit": git_commit()}
    if a1_from is not None:
        source = a1_from.info
        info["a1_source"] = source.get("a1_source") or {key: source.get(key) for key in ("workdir", "command", "commit")}
    return info


def is_export(folder) -> bool:
    """A folder that export-weights wrote (its weights.json names the format)."""
    from scemos_jax.folder_safety import read_json_object

    data = read_json_object(pathlib.Path(folder) / MANIFEST)
    return data is not None and data.get("format") == FORMAT


def write_export(out, files: dict[str, bytes], info: dict, previous: dict | None) -> None:
    """Each file atomically, the manifest last; files of the `previous` manifest this one lacks are
    removed after it (a reader sees the old export or the new one)."""
    from scemos_jax.io_utils import atomic_write_bytes, atomic_write_json

    out = pathlib.Path(out)
    for rel, data in files.items():
        atomic_write_bytes(out / rel, data)
    atomic_write_json(out / MANIFEST, info)
    for rel in sorted(set((previous or {}).get("files", {})) - set(files)):
        (out / rel).unlink(missing_ok=True)


# ------------------------------------------------------------------------------------- reading


def resolve(name_or_path: str) -> pathlib.Path:
    """An exported folder as given, else the release of that name shipped with the package."""
    path = pathlib.Path(name_or_path)
    if path.is_dir():
        return path.resolve()
    shipped = shipped_weights_dir() / name_or_path
    if "/" not in name_or_path and shipped.is_dir():
        return shipped
    names = sorted(p.name for p in shipped_weights_dir().iterdir() if (p / MANIFEST).is_file()) \
        if shipped_weights_dir().is_dir() else []
    raise DataError(f"--weights {name_or_path}: no such folder, and no shipped release of that name "
                    f"(shipped: {', '.join(names) or 'none'})")


def shipped_weights_dir() -> pathlib.Path:
    """The releases shipped inside the package (src/scemos_jax/weights/NAME/, package data)."""
    import scemos_jax

    return pathlib.Path(scemos_jax.__file__).parent / "weights"


class Export:
    """An exported folder, its manifest read: `read(rel)` gives a file's bytes after checking its SHA-256."""

    def __init__(self, folder):
        self.folder = pathlib.Path(folder)
        path = self.folder / MANIFEST
        try:
            self.info = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DataError(f"{path}: missing (not a folder `scemos export-weights` wrote)") from None
        except (OSError, ValueError) as exc:
            raise DataError(f"{path}: not readable JSON ({exc})") from None
        if not isinstance(self.info, dict) or self.info.get("format") != FORMAT:
            raise DataError(f"{path}: not a scemos weights manifest (format {FORMAT!r})")
        if int(self.info.get("version", 0)) > VERSION:
            raise DataError(f"{path}: version {self.info.get('version')} is newer than this scemos reads ({VERSION})")

    def has(self, rel: str) -> bool:
        return rel in self.info.get("files", {})

    def read(self, rel: str) -> bytes:
        path = self.folder / rel
        entry = self.info.get("files", {}).get(rel)
        if entry is None:
            raise DataError(f"{path}: not listed in {self.folder / MANIFEST}")
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise DataError(f"{path}: missing (listed in {MANIFEST})") from None
        if hashlib.sha256(data).hexdigest() != entry["sha256"]:
            raise DataError(f"{path}: SHA-256 does not match {MANIFEST} (a damaged or changed file; export again)")
        return data

    def model(self, name: str) -> tuple[dict, object, dict]:
        """(info of <name>.json, its config as a ConfigDict, variables float32) of one exported model."""
        from scemos_jax import configs

        info = json.loads(self.read(f"{name}.json"))
        config = configs.config_from_dict(info["config"])  # an export made before a task's rename too
        expected = name.split("/")[-1]  # each model is named after its task
        if config.get("task") != expected:
            raise DataError(f"{self.folder / name}.json: task is {info.get('task')!r}, expected {expected!r}")
        variables = decode_variables(self.read(f"{name}.safetensors"), self.folder / f"{name}.safetensors")
        return info, config, variables

    def stats(self, part: str = ""):
        """The normalisation statistics (motion.normalize.NormStats) of the export or of its `part` (a1)."""
        from scemos_jax.motion.normalize import load_stats

        rel = f"{part}/{layout.STATS}" if part else layout.STATS
        self.read(rel)  # its digest
        return load_stats(self.folder / rel)

    def pipeline_config(self):
        from scemos_jax import configs

        return configs.config_from_dict(json.loads(self.read(PIPELINE)))
