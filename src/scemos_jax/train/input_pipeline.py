"""The grain input pipeline of every training task (docs/pipeline.md).

`make_train_iterator(config, task_name, local_batch, process_index, process_count)` returns a grain
DatasetIterator of numpy batch dicts with fixed shapes: the records of the train split (windows,
spans) are sharded per host (`records[process_index::process_count]`: disjoint, covering), shuffled
with `config.data.shuffle_seed` (reshuffled each epoch), repeated forever, loaded by the task's
loader (features/loaders.py) and batched (drop remainder). With `config.data.num_workers > 0` the
loading runs in that many worker processes (`mp_prefetch`), otherwise in threads of this process.
`get_state`/`set_state` round-trip: a restored iterator yields exactly the batches that follow.
Planner records that are navigation spans appear `rows.nav_weight` times as often (a
seeded, fixed repetition of the record list before the shuffle), and each drawn row applies the
loader's training draws through grain's `random_map` (seeded per element: reproducible, resumable).

`make_eval_iterator(...)` streams the val split once, in order, the last batch padded with
records of weight 0 (the "weight" key) so every batch has the same shape.
"""

from __future__ import annotations

import grain
import numpy as np

from scemos_jax.errors import DataError, ScemosError
from scemos_jax.features import cache
from scemos_jax.features.loaders import EvaluatorLoader, Padded, PlannerLoader, SceneSensor, WindowLoader
from scemos_jax.features.planner_samples import annotation_tokens, is_navigation, split_span
from scemos_jax.features.windows import model_frame_of, window_index

TASKS = ("tokenizer", "refiner", "planner", "evaluator")
DEFAULT_WINDOW_STRIDE = 4  # model frames between window starts: one token


def window_stride(config) -> int:
    return int(config.data.get("window_stride", DEFAULT_WINDOW_STRIDE) or DEFAULT_WINDOW_STRIDE)


# --------------------------------------------------------------------------------- records


def _motion(config) -> tuple[str, cache.MotionCache]:
    directory = cache.part_dir(config, "motion")
    return directory, cache.MotionCache(directory)


def window_records(motion: cache.MotionCache, split: str, window: int, stride: int) -> np.ndarray:
    """(M, 2) (motion-cache sequence index, start frame) of the windows of `split`."""
    indices = motion.indices(split)
    local = window_index([int(motion.sequences[i]["length"]) for i in indices], window, stride)
    if len(local):
        local[:, 0] = np.asarray(indices, np.int64)[local[:, 0]]
    return local


PLANNER_DATA = {"p_inner_start": 0.0, "p_bos": 0.0, "nav_weight": 1.0}  # config.rows defaults


def planner_data(config) -> dict:
    """config.rows (the planner's training draws) with its defaults (docs/training.md)."""
    block = dict(config.get("rows", None) or {})
    unknown = set(block) - set(PLANNER_DATA)
    if unknown:
        raise ScemosError(f"config.rows: unknown keys {sorted(unknown)}; known: {sorted(PLANNER_DATA)}")
    out = {k: float(block.get(k, v)) for k, v in PLANNER_DATA.items()}
    for key in ("p_inner_start", "p_bos"):
        if not 0.0 <= out[key] <= 1.0:
            raise ScemosError(f"config.rows.{key} = {out[key]}: must be a probability in [0, 1]")
    if not out["nav_weight"] >= 1.0:
        raise ScemosError(f"config.rows.nav_weight = {out['nav_weight']}: must be >= 1 (1: no oversampling)")
    return out


def planner_records(config, motion: cache.MotionCache, tokens, text: cache.TextCache, split: str) -> np.ndarray:
    """(M, 8) (sequence index, chunk start, chunk end, ends, text row, annotation token start, annotation
    token end, navigation 0/1) of the window-sized chunks of the annotations of `split`."""
    from scemos_jax.dataset.reader import open_dataset

    ds = open_dataset(str(config.data.root))
    fpt, window_tokens = int(config.data.frames_per_token), int(config.data.tokens_per_window)
    rows = []
    for i in motion.indices(split):
        record = motion.sequences[i]
        n_tok = int(tokens.by_id[record["id"]]["num_tokens"])
        root = motion.root[motion.rows(i)]
        for a in ds.sequence(record["id"]).annotations:
            t0, t1 = annotation_tokens(a.start, a.end, record["fps"], motion.fps, fpt, n_tok)
            nav = int(is_navigation(root, t0 * fpt, t1 * fpt - 1, a.target is not None))
            rows += [(i, s.start, s.end, int(s.ends), text.lookup(a.text), t0, t1, nav)
                     for s in split_span(t0, t1, window_tokens)]
    return np.asarray(rows, np.int64).reshape(-1, 8)


def oversample(indices: np.ndarray, navigation: np.ndarray, weight: float, seed: int) -> np.ndarray:
    """`indices` with each navigation entry repeated ⌊weight⌋ times, +1 with probability frac(weight)
    (drawn once from `seed`): navigation spans are drawn `weight` times as often on average."""
    nav = np.asarray(navigation, bool)
    whole, frac = int(np.floor(weight)), float(weight - np.floor(weight))
    extra = np.random.default_rng([int(seed), 0x0E5A]).random(len(indices)) < frac
    counts = np.where(nav, whole + extra, 1)
    return np.repeat(np.asarray(indices, np.int64), counts)


def evaluator_records(config, motion: cache.MotionCache, text: cache.TextCache, split: str) -> np.ndarray:
    """(M, 4) (sequence index, first model frame, frames, text row): each annotation's first window."""
    from scemos_jax.dataset.reader import open_dataset

    ds = open_dataset(str(config.data.root))
    window = int(config.data.window)
    rows = []
    for i in motion.indices(split):
        record = motion.sequences[i]
        for a in ds.sequence(record["id"]).annotations:
            f0, f1 = (int(v) for v in model_frame_of([a.start, a.end], record["fps"], motion.fps))
            f1 = min(f1, int(record["length"]), f0 + window)
            if f1 - f0 >= 2:
                rows.append((i, f0, f1 - f0, text.lookup(a.text)))
    return np.asarray(rows, np.int64).reshape(-1, 4)


# ----------------------------------------------------------------------------------- tasks


def make_source(config, task_name: str, split: str):
    """(records (M, k) int64, loader) of `task_name` on `split`; checks the cache first."""
    if task_name not in TASKS:
        raise ScemosError(f"unknown task {task_name!r} for the data pipeline (known: {', '.join(TASKS)})")
    cache.check_cache(config)
    motion_dir, motion = _motion(config)
    window, fpt = int(config.data.window), int(config.data.frames_per_token)
    if window % fpt:
        raise ScemosError(f"data.window={window} is not a multiple of data.frames_per_token={fpt}")
    if task_name in ("tokenizer", "refiner"):
        records = window_records(motion, split, window, window_stride(config))
        sensor = tokens_dir = None
        if task_name == "tokenizer" and config.scene.repr in ("heightmap", "voxel"):
            hm = cache.part_dir(config, "heightmap")
            sensor = SceneSensor(str(config.data.root), str(config.scene.repr), int(config.scene.grid),
                                 float(config.scene.radius), float(config.scene.ceiling_cut),
                                 float(config.scene.get("voxel_height", 1.2)),
                                 hm if config.scene.repr == "heightmap" and cache.is_complete(hm) else None)
        if task_name == "refiner":
            from scemos_jax.train.tokens import open_tokens
            tokens_dir = open_tokens(config, cache.part_key(config, "motion")).directory
        return records, WindowLoader(motion_dir, records, window, fpt, sensor, tokens_dir)
    text_dir = cache.part_dir(config, "text")
    text = cache.TextCache(text_dir)
    if task_name == "evaluator":
        records = evaluator_records(config, motion, text, split)
        return records, EvaluatorLoader(motion_dir, text_dir, records, window)
    from scemos_jax.train.tokens import open_tokens

    tokens = open_tokens(config, cache.part_key(config, "motion"))
    k = int(config.model.get("codebook_size", tokens.codebook_size)) if "model" in config else tokens.codebook_size
    if k != tokens.codebook_size:
        raise ScemosError(f"model.codebook_size={k} but the tokens in {tokens.directory} use "
                          f"{tokens.codebook_size} codes; set --config.model.codebook_size={tokens.codebook_size}")
    records = planner_records(config, motion, tokens, text, split)
    bevfeat = cache.part_dir(config, "bevfeat") if str(config.encoders.bev) == "dinov2" else None
    draws = planner_data(config)
    loader = PlannerLoader(motion_dir, tokens.directory, text_dir, cache.part_dir(config, "bev"), bevfeat, records,
                           int(config.data.sequence_tokens), int(config.data.tokens_per_window), fpt,
                           draws["p_inner_start"], draws["p_bos"])
    return records, loader


def host_shard(num_records: int, process_index: int, process_count: int) -> np.ndarray:
    """Record indices of one host: every process_count-th from process_index (disjoint, covering)."""
    return np.arange(int(num_records))[int(process_index)::int(process_count)]


def _read_options(config) -> grain.ReadOptions:
    # Threads overlap Embree casts and memory-map reads; workers add processes on top.
    return grain.ReadOptions(num_threads=2, prefetch_buffer_size=max(2, int(config.data.get("prefetch", 2))))


def _finish(ds: grain.MapDataset, config) -> grain.DatasetIterator:
    it = ds.to_iter_dataset(_read_options(config))
    workers = int(config.data.get("num_workers", 0) or 0)
    if workers > 0:
        it = it.mp_prefetch(grain.MultiprocessingOptions(num_workers=workers))
    return iter(it)


def make_train_iterator(config, task_name: str, local_batch: int, process_index: int = 0,
                        process_count: int = 1) -> grain.DatasetIterator:
    """Endless, shuffled, per-host-sharded batches of the train split for `task_name`."""
    if not 0 <= process_index < process_count:
        raise ScemosError(f"process_index {process_index} is outside 0..{process_count - 1}")
    split = str(config.data.get("split", "train") or "train")
    records, loader = make_source(config, task_name, split)
    shard = host_shard(len(records), process_index, process_count)
    if len(shard) == 0:
        raise DataError(f"{config.data.root}: the {split} split gives {len(records)} {task_name} examples, too few "
                        f"for {process_count} host(s) (windows need {int(config.data.window)} model frames at "
                        f"{float(config.data.fps):g} fps)")
    seed = int(config.data.get("shuffle_seed", 0))
    if task_name == "planner":
        shard = oversample(shard, records[shard, 7], planner_data(config)["nav_weight"], seed)
    ds = grain.MapDataset.source(shard.tolist()).shuffle(seed=seed).repeat()
    if task_name == "planner":  # chunk and context draws, different each epoch
        ds = ds.random_map(loader.draw, seed=seed)
    else:
        ds = ds.map(loader)
    ds = ds.batch(int(local_batch), drop_remainder=True)
    return _finish(ds, config)


def make_eval_iterator(config, task_name: str, local_batch: int, process_index: int = 0, process_count: int = 1,
                       split: str = "val") -> grain.DatasetIterator:
    """One ordered pass over `split`, per-host sharded, the last batch padded (weight 0)."""
    records, loader = make_source(config, task_name, split)
    shard = host_shard(len(records), process_index, process_count).tolist()
    if not shard:
        raise DataError(f"{config.data.root}: the {split} split gives no {task_name} examples")
    pad = -len(shard) % int(local_batch)
    template = loader(shard[0])
    ds = grain.MapDataset.source(shard + [-1] * pad).map(Padded(loader, template))
    return _finish(ds.batch(int(local_batch), drop_remainder=True), config)
