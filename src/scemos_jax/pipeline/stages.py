"""The pipeline's stages, in order, each resumable and skipped when its marker says it is done.

    prepare      fill the feature cache for every model (scemos prepare), copy W/stats.npz
    tokenizer    train the motion tokenizer (a VQ-VAE) in W/tokenizer (scemos train; resumes from its checkpoints)
    tokenize     codes + reconstructions of every sequence (scemos tokenize)
    planner      train W/planner on the tokens
    refiner      train W/refiner on the reconstructions
    evaluator    train W/evaluator (FID features) on the training split
    a1_*         the A1 baseline (scene-agnostic tokenizer, its planner and refiner), when enabled
    evaluate     W/manifest.json, W/report.json, W/report.md

A stage's hash covers its config block and the hashes of the stages it reads, so changing the
tokenizer reruns tokenize, planner and refiner but not the evaluator. `config.checkpoint = "best"`
makes tokenize, the planner and refiner (through their tokens) and evaluate read each model's best
checkpoint by validation loss; it enters those hashes only then, so "latest" keeps the hashes of
runs made before the key. Payloads spell each task as it was first named (`_cfg`), so renaming a
task (the tokenizer's was "vqvae") leaves the hashes, and the finished stages of older runs, as they were;
a key added later (`_ADDED_KEYS`) enters a hash only when set away from the value that trains as before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import pathlib
import shutil
import time
from typing import Callable

import ml_collections

from scemos_jax import configs, folder_safety
from scemos_jax import workdir as layout
from scemos_jax.dataset.validate import require_valid_dataset
from scemos_jax.errors import ScemosError
from scemos_jax import model_configs
from scemos_jax.pipeline import markers
from scemos_jax.train import distributed


@dataclasses.dataclass
class Stage:
    """name; deps: stages whose hashes feed this one's; payload: the config it depends on (JSON-able);
    run(ctx) -> outputs dict; folder: the folder it trains in (for stale-output checks), if any."""

    name: str
    deps: tuple
    payload: object
    run: Callable[["Context"], dict]
    folder: pathlib.Path | None = None

    @property
    def trains(self) -> bool:
        """A training stage: the one kind that runs across several processes."""
        return self.folder is not None


@dataclasses.dataclass
class Context:
    config: ml_collections.ConfigDict
    workdir: pathlib.Path
    force: bool
    progress: bool
    workers: int | None
    log: Callable[[str], None]


def _train(cfg: ml_collections.ConfigDict, folder: pathlib.Path):
    def run(ctx: Context) -> dict:
        from scemos_jax.train.loop import train
        from scemos_jax.train.tasks import get_task

        train(cfg, folder, get_task(cfg), force=ctx.force, progress=ctx.progress)
        return {"workdir": str(folder)}
    return run


def _tokenize(folder: pathlib.Path, which: str):
    def run(ctx: Context) -> dict:
        from scemos_jax.train.tokens import tokenize_workdir

        out, _ = tokenize_workdir(str(folder), progress=ctx.progress, which=which)
        return {"tokens": out}
    return run


def _prepare(model_cfgs: list, stats_targets: list):
    def run(ctx: Context) -> dict:
        from scemos_jax.features import cache
        from scemos_jax.features.prepare import prepare

        for cfg in model_cfgs:
            prepare(cfg, None, ctx.workers, progress=ctx.progress, log=lambda line: ctx.log(f"  {line}"))
        motion_dir = cache.part_dir(model_cfgs[0], "motion")
        for target in stats_targets:
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{target.name}.tmp")
            shutil.copyfile(pathlib.Path(motion_dir) / "stats.npz", tmp)
            tmp.replace(target)  # atomic: generation never reads half a file
        return {"motion_cache": motion_dir, "stats": [str(t) for t in stats_targets]}
    return run


def _evaluate(ctx: Context) -> dict:
    from scemos_jax.evaluate.runner import evaluate_workdir

    report = evaluate_workdir(ctx.workdir, ctx.config, progress=ctx.progress, log=ctx.log,
                              which=model_configs.checkpoint_choice(ctx.config))
    return {"report": str(ctx.workdir / layout.REPORT_JSON), "cases": report["manifest"]["num_cases"]}


# today's task name -> the one stage hashes spell (configs.RENAMED_TASKS, inverted)
_HASHED_TASK = {new: old for old, new in configs.RENAMED_TASKS.items()}


# keys added after runs were made -> the value that trains as those runs did (left out of the hash)
_ADDED_KEYS = {("model", "loss", "goal_augment"): "none",
               **{(key,): old for (_, key), old in configs.ADDED_PIPELINE_KEYS.items()}}


def _cfg(c: ml_collections.ConfigDict) -> dict:
    """The JSON payload of a config block, its task spelled as hashes spell it (_HASHED_TASK), without
    the added keys (_ADDED_KEYS) that hold their old value."""
    out = json.loads(configs.config_to_json(c))
    if out.get("task") in _HASHED_TASK:
        out["task"] = _HASHED_TASK[out["task"]]
    for path, old in _ADDED_KEYS.items():
        *parents, key = path
        block = out
        for p in parents:
            block = block.get(p) if isinstance(block, dict) else None
        if isinstance(block, dict) and key in block and block[key] == old:
            del block[key]
    return out


def _choice(which: str) -> dict:
    """What the checkpoint choice adds to a reading stage's payload: nothing for "latest"."""
    return {} if which == "latest" else {"checkpoint": which}


def build_stages(config: ml_collections.ConfigDict, workdir) -> list[Stage]:
    """Every stage of `config` in order (the A1 stages only when config.baselines.a1)."""
    model_configs.check_pipeline_config(config)
    which = model_configs.checkpoint_choice(config)
    w = pathlib.Path(workdir).resolve()
    cfg = {name: model_configs.model_config(config, name, w) for name in model_configs.MODEL_BLOCKS}
    use_a1 = bool(config.get("baselines", {}).get("a1", False))
    a1_dir = layout.baseline_dir(w)
    prep_cfgs = [cfg[n] for n in model_configs.MODEL_BLOCKS]
    stats = [w / layout.STATS]
    if use_a1:
        cfg["a1_tokenizer"] = model_configs.model_config(config, "a1_tokenizer", w)
        cfg["a1_planner"] = model_configs.model_config(config, "planner", w, "a1_tokenizer", a1_dir / layout.TOKENIZER)
        cfg["a1_refiner"] = model_configs.model_config(config, "refiner", w, "a1_tokenizer", a1_dir / layout.TOKENIZER)
        prep_cfgs.append(cfg["a1_tokenizer"])
        stats.append(a1_dir / layout.STATS)
    from scemos_jax.features.cache import dataset_identity

    identity = dataset_identity(str(config.data.root))
    prep_payload = {"dataset": identity, "inputs": [{k: _cfg(c)[k] for k in ("data", "scene", "encoders", "task")}
                                                    for c in prep_cfgs]}
    tok, pl, rf, ev = (w / n for n in (layout.TOKENIZER, layout.PLANNER, layout.REFINER, layout.EVALUATOR))
    stages = [
        Stage("prepare", (), prep_payload, _prepare(prep_cfgs, stats)),
        Stage("tokenizer", ("prepare",), _cfg(cfg["tokenizer"]), _train(cfg["tokenizer"], tok), tok),
        Stage("tokenize", ("tokenizer",), _choice(which) or None, _tokenize(tok, which)),
        Stage("planner", ("tokenize",), _cfg(cfg["planner"]), _train(cfg["planner"], pl), pl),
        Stage("refiner", ("tokenize",), _cfg(cfg["refiner"]), _train(cfg["refiner"], rf), rf),
        Stage("evaluator", ("prepare",), _cfg(cfg["evaluator"]), _train(cfg["evaluator"], ev), ev),
    ]
    model_stages = ["planner", "refiner", "evaluator"]
    if use_a1:
        a_tok, a_pl, a_rf = (a1_dir / n for n in (layout.TOKENIZER, layout.PLANNER, layout.REFINER))
        stages += [
            Stage("a1_tokenizer", ("prepare",), _cfg(cfg["a1_tokenizer"]), _train(cfg["a1_tokenizer"], a_tok), a_tok),
            Stage("a1_tokenize", ("a1_tokenizer",), _choice(which) or None, _tokenize(a_tok, which)),
            Stage("a1_planner", ("a1_tokenize",), _cfg(cfg["a1_planner"]), _train(cfg["a1_planner"], a_pl), a_pl),
            Stage("a1_refiner", ("a1_tokenize",), _cfg(cfg["a1_refiner"]), _train(cfg["a1_refiner"], a_rf), a_rf),
        ]
        model_stages += ["a1_planner", "a1_refiner"]
    eval_payload = {**{k: _cfg(config[k]) for k in ("generate", "evaluate") if k in config}, **_choice(which)}
    stages.append(Stage("evaluate", tuple(model_stages), eval_payload, _evaluate))
    return stages


STAGE_NAMES = ("prepare", "tokenizer", "tokenize", "planner", "refiner", "evaluator",
               "a1_tokenizer", "a1_tokenize", "a1_planner", "a1_refiner", "evaluate")


def stage_hashes(stages: list[Stage]) -> dict[str, str]:
    out: dict[str, str] = {}
    for s in stages:
        out[s.name] = markers.stage_hash(s.name, s.payload, [out[d] for d in s.deps])
    return out


def plan_stages(config, workdir) -> list[tuple[str, str, str]]:
    """[(stage, hash, "done" | "run")] without running anything."""
    stages = build_stages(config, workdir)
    hashes = stage_hashes(stages)
    return [(s.name, hashes[s.name], "done" if markers.is_done(workdir, s.name, hashes[s.name]) else "run")
            for s in stages]


def _check_stale(ctx: Context, stage: Stage, digest: str) -> None:
    """A finished stage whose inputs changed: its folder holds another run; refuse unless forced."""
    old = markers.read_marker(ctx.workdir, stage.name)
    if old is None or old.get("hash") == digest or stage.folder is None or not stage.folder.exists():
        return
    if not ctx.force:
        raise ScemosError(f"stage {stage.name}: its inputs changed since {stage.folder} was trained "
                          f"(hash {old.get('hash')} -> {digest}); use a new --workdir, or --force to move "
                          "the old folder aside and train again")
    # A free name: an earlier run moved aside under the same hash is kept, not replaced.
    aside = folder_safety.free_name(stage.folder.with_name(f"{stage.folder.name}.stale-{old.get('hash')}"))
    if distributed.is_main():  # the others wait at the barrier after this check
        stage.folder.rename(aside)
    ctx.log(f"stage {stage.name}: moved the old run aside to {aside}")


def run_pipeline(config: ml_collections.ConfigDict, workdir, *, only: list[str] | None = None,
                 force: bool = False, progress: bool = True, workers: int | None = None,
                 log: Callable[[str], None] = print) -> list[tuple[str, str]]:
    """Run every stage not yet done (or only those named in `only`, in pipeline order).

    Returns [(stage, "ran" | "skipped")]. A stage named in `only` whose upstream is not done is an
    error naming what to run first.
    """
    w = pathlib.Path(workdir).resolve()
    stages = build_stages(config, w)
    require_valid_dataset(str(config.data.root), float(config.data.fps))  # before any stage or write
    # One pipeline per workdir, held by process 0 of a multi-process run; creates it.
    with folder_safety.folder_lock(w) if distributed.is_main() else contextlib.nullcontext():
        w.mkdir(parents=True, exist_ok=True)
        distributed.barrier("scemos_pipeline_workdir")  # the others read it only once it exists
        check_pipeline_workdir(w)
        return _run_stages(config, w, stages, only, force, progress, workers, log)


def is_pipeline_config(data) -> bool:
    """A W/config.json that `scemos pipeline` wrote (it has the model and evaluation blocks)."""
    return isinstance(data, dict) and all(isinstance(data.get(k), dict) for k in ("tokenizer", "planner", "evaluate"))


def check_pipeline_workdir(w: pathlib.Path) -> None:
    """Refuse a folder that is not a pipeline workdir scemos made but holds files the pipeline writes."""
    path = w / configs.CONFIG_FILENAME
    if path.exists():
        if not is_pipeline_config(folder_safety.read_json_object(path)):
            raise folder_safety.UnsafeOutput(f"{path}: is not a config that scemos pipeline wrote, so {w} is not a "
                                             f"pipeline workdir; {folder_safety.PICK_ANOTHER} for --workdir")
        return
    folder_safety.refuse_overwrite([w / n for n in layout.OUTPUTS], ours=False, what="a pipeline workdir",
                                   where=str(w))


def _run_stages(config, w: pathlib.Path, stages: list, only, force: bool, progress: bool, workers,
                log) -> list[tuple[str, str]]:
    names = [s.name for s in stages]
    unknown = [n for n in only or [] if n not in names]
    if unknown:
        raise ScemosError(f"unknown stage(s) {', '.join(unknown)}; this config has {', '.join(names)}")
    hashes = stage_hashes(stages)
    _refuse_one_process_stages(stages, hashes, w, only)
    if distributed.is_main():
        configs.atomic_write_text(w / configs.CONFIG_FILENAME, configs.config_to_json(config) + "\n")
    ctx = Context(config, w, force, progress, workers, log)
    done: list[tuple[str, str]] = []
    for s in stages:
        if only is not None and s.name not in only:
            continue
        digest = hashes[s.name]
        if markers.is_done(w, s.name, digest):
            log(f"stage {s.name}: skip (done, hash {digest})")
            done.append((s.name, "skipped"))
            continue
        pending = [d for d in s.deps if not markers.is_done(w, d, hashes[d])]
        if pending:
            raise ScemosError(f"stage {s.name} needs {', '.join(pending)} first")
        _check_stale(ctx, s, digest)
        distributed.barrier(f"scemos_pipeline_{s.name}_start")
        log(f"stage {s.name}: run (hash {digest})")
        t0 = time.perf_counter()
        outputs = s.run(ctx)
        seconds = time.perf_counter() - t0
        if distributed.is_main():
            markers.write_marker(w, s.name, digest, seconds, outputs)
        distributed.barrier(f"scemos_pipeline_{s.name}_done")  # every process sees the marker next
        log(f"stage {s.name}: done in {seconds:.1f} s")
        done.append((s.name, "ran"))
    return done


def _refuse_one_process_stages(stages: list, hashes: dict, w: pathlib.Path, only) -> None:
    """Across several processes only training stages run: prepare, tokenize and evaluate read and
    write whole caches and reports from one process, so they are run first (or after) on their own."""
    import jax

    if jax.process_count() == 1:
        return
    pending = [s.name for s in stages if (only is None or s.name in only) and not s.trains
               and not markers.is_done(w, s.name, hashes[s.name])]
    if pending:
        trains = ",".join(s.name for s in stages if s.trains)
        raise ScemosError(f"stage(s) {', '.join(pending)} run in one process only: across processes name "
                          f"training stages with --only (of {trains}) and run the others without "
                          "--num-processes/--distributed (docs/training.md)")
