"""`scemos evaluate`: run every manifest case through each method and score it (docs/evaluation.md).

Rows of Table 1: "SceMoS" (W's models, scene read online from the generated motion), "SceMoS
without refiner" (the same samples with the decoded root velocities kept), "ground truth" (the
test motion of each case: the reference row), "A1" (the scene-agnostic baseline, when
W/baselines/a1 is trained) and "SceMoS, BEV shuffled" (each case planned with another case's BEV;
only when `generate()` accepts `bev_scenes`). Table 2: reconstruction of each trained tokenizer.
"""

from __future__ import annotations

import pathlib
import subprocess
from typing import Callable

import numpy as np
from tqdm import tqdm

from scemos_jax.evaluate import metrics
from scemos_jax.evaluate.cases import contact_spec, goal_spec
from scemos_jax.evaluate.manifest import manifest_for
from scemos_jax.evaluate.report import write_report
from scemos_jax.pipeline import layout
from scemos_jax.scene.mitsuba_variant import select_variant

TABLE1_METRICS = ("fid", "diversity", "pfc", "foot_skate", "contact", "goal_reach",
                  "penetration_mean_cm", "penetration_max_cm")


class SceneCache:
    """Dataset scenes and their voxel SDFs, built once per scene id."""

    def __init__(self, ds, voxel: float):
        self.ds, self.voxel, self._sdf = ds, float(voxel), {}

    def sdf(self, scene_id: str):
        from scemos_jax.evaluate.scene_sdf import VoxelSDF

        if scene_id not in self._sdf:
            self._sdf[scene_id] = VoxelSDF(self.ds.scene(scene_id).raw, voxel=self.voxel)
        return self._sdf[scene_id]


def ground_truth_motions(ds, cases: list, fps: float) -> list[np.ndarray]:
    """Each case's test motion over its annotation, resampled to the model rate, cut to its frames."""
    from scemos_jax.motion.resample import resample

    out = []
    for c in cases:
        seq = ds.sequence(c["sequence"])
        j = np.asarray(seq.joints[c["capture"][0]:c["capture"][1]], np.float64)
        j = resample(j, seq.fps, fps) if seq.fps != fps else j
        out.append(j[:max(int(c["frames"]), 3)])
    return out


def generate_cases(models, ds, cases: list, gen_cfg, progress: bool, bev_scenes=None,
                   unrefined: list | None = None) -> list[np.ndarray]:
    """Generated world joints (T, 22, 3) per case, in batches of gen_cfg.batch; a batch's sampling
    seed is the seed of its first case, its frame budget the longest case's. `unrefined`, when a
    list, receives the same motions before the refiner replaced their root velocities."""
    from scemos_jax.generate import generate

    batch = max(1, int(gen_cfg.get("batch", 8)))
    out = []
    bar = tqdm(total=len(cases), desc="generate", unit="case", disable=not progress)
    for b0 in range(0, len(cases), batch):
        group = cases[b0:b0 + batch]
        scenes = [ds.scene(c["scene"]) for c in group]
        kwargs = dict(starts=np.array([c["start"] for c in group]), yaws=np.array([c["yaw"] for c in group]),
                      frames=max(c["frames"] for c in group), seed=int(group[0]["seed"]),
                      cfg_scale=float(gen_cfg.cfg_scale), temperature=float(gen_cfg.temperature),
                      top_k=int(gen_cfg.top_k), greedy=bool(gen_cfg.greedy),
                      bev_every=int(gen_cfg.bev_every) or None)
        if bev_scenes is not None:
            kwargs["bev_scenes"] = [ds.scene(bev_scenes[b0 + i]) for i in range(len(group))]
        motions = generate(models, scenes, [c["instructions"] for c in group], **kwargs)
        out += [np.asarray(m.joints, np.float64)[:c["frames"]] for m, c in zip(motions, group)]
        if unrefined is not None:
            unrefined += [np.asarray(m.unrefined_joints, np.float64)[:c["frames"]] for m, c in zip(motions, group)]
        bar.update(len(group))
    bar.close()
    return out


def score_row(motions: list, reference_emb, embedder, cases: list, scenes: SceneCache, fps: float,
              self_reference: bool = False) -> dict:
    """Table 1 metrics of one method's motions (one per case)."""
    emb = embedder.embed(motions, fps)
    if self_reference:  # the ground-truth row: FID between its two halves (the sampling noise floor)
        fid = metrics.fid(emb[0::2], emb[1::2]) if len(emb) >= 4 else None
    else:  # a Gaussian fit needs two samples on each side
        fid = metrics.fid(emb, reference_emb) if len(emb) >= 2 and len(reference_emb) >= 2 else None
    usable = [m for m in motions if len(m) >= 3]
    pen_mean, pen_max = metrics.penetration_cm(motions, [scenes.sdf(c["scene"]) for c in cases])
    contact, n_contact = metrics.contact(motions, fps, [contact_spec(scenes.ds.scene(c["scene"]), c) for c in cases])
    goal, n_goal = metrics.goal_reach(motions, [goal_spec(scenes.ds.scene(c["scene"]), c) for c in cases])
    return {"fid": fid, "diversity": metrics.diversity(emb, num_pairs=300, seed=0) if len(emb) >= 2 else None,
            "pfc": metrics.pfc(usable, fps), "foot_skate": metrics.foot_skate(motions, fps),
            "contact": contact, "goal_reach": goal, "penetration_mean_cm": pen_mean,
            "penetration_max_cm": pen_max, "counts": {"cases": len(motions), "interaction_frames": n_contact,
                                                     "goal_cases": n_goal}}


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=pathlib.Path(__file__).resolve().parent)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _accepts_bev_scenes() -> bool:
    import inspect

    from scemos_jax.generate import generate
    return "bev_scenes" in inspect.signature(generate).parameters


def evaluate_workdir(workdir, config, out: str | None = None, progress: bool = True,
                     log: Callable[[str], None] = print) -> dict:
    """Build (or read) W/manifest.json, score every row, write `out` (default W/report.json) + .md."""
    from scemos_jax.data import open_dataset
    from scemos_jax.data.cache import dataset_identity
    from scemos_jax.evaluate.embed import MotionEmbedder
    from scemos_jax.evaluate.reconstruction import reconstruction_row
    from scemos_jax.generate import load_models
    from scemos_jax.motion.normalize import load_stats
    from scemos_jax.pipeline import blocks

    w = pathlib.Path(workdir).resolve()
    root = str(config.data.root)
    ev = config.evaluate
    fps = float(config.data.fps)
    manifest = manifest_for(w / layout.MANIFEST, root, fps, ev.max_cases, ev.max_frames, ev.min_frames, ev.seed)
    cases = manifest["cases"]
    log(f"evaluate: {len(cases)} cases (manifest {manifest['hash'][:12]})")
    ds = open_dataset(root)
    scenes = SceneCache(ds, float(ev.get("voxel", 0.02)))
    embedder = MotionEmbedder(w / layout.EVALUATOR, load_stats(w / layout.STATS))
    notes = []

    gt = ground_truth_motions(ds, cases, fps)
    gt_emb = embedder.embed(gt, fps)
    rows = {"ground truth": score_row(gt, gt_emb, embedder, cases, scenes, fps, self_reference=True)}
    models = load_models(w)
    unrefined = []
    rows["SceMoS"] = score_row(generate_cases(models, ds, cases, config.generate, progress, unrefined=unrefined),
                               gt_emb, embedder, cases, scenes, fps)
    if bool(ev.get("without_refiner", True)) and models.refiner is not None:
        # The same samples with the decoded root kept: what the refiner changes, and nothing else.
        rows["SceMoS without refiner"] = score_row(unrefined, gt_emb, embedder, cases, scenes, fps)
    if bool(ev.get("shuffled_bev", True)):
        if _accepts_bev_scenes():
            perm = np.random.default_rng(int(ev.seed)).permutation(len(cases))
            perm = np.roll(np.arange(len(cases)), 1) if len(cases) > 1 and (perm == np.arange(len(cases))).any() else perm
            bev = [cases[int(j)]["scene"] for j in perm]
            rows["SceMoS, BEV shuffled"] = score_row(
                generate_cases(models, ds, cases, config.generate, progress, bev_scenes=bev), gt_emb, embedder,
                cases, scenes, fps)
        else:
            notes.append("SceMoS with shuffled BEV not run: scemos_jax.generate.generate() takes no bev_scenes")
    a1 = layout.baseline_dir(w)
    if (a1 / layout.PLANNER / "checkpoints").is_dir():
        rows["A1 (scene-agnostic tokenizer)"] = score_row(
            generate_cases(load_models(a1), ds, cases, config.generate, progress), gt_emb, embedder, cases,
            scenes, fps)

    table2 = {}
    tok_cfg = blocks.model_config(config, "tokenizer", w)
    table2["SceMoS tokenizer (height map)"] = reconstruction_row(tok_cfg, str(w / layout.TOKENIZER), scenes.sdf)
    if (a1 / layout.TOKENIZER / "tokens").is_dir():
        a1_cfg = blocks.model_config(config, "a1_tokenizer", w)
        table2["A1 (scene-agnostic)"] = reconstruction_row(a1_cfg, str(a1 / layout.TOKENIZER), scenes.sdf)

    report = {
        "dataset": {"root": str(pathlib.Path(root).resolve()), "identity": dataset_identity(root), "name": ds.name,
                    "source": ds.source, "split": "test"},
        "encoders": {"text": {"name": str(config.encoders.text), "checkpoint": str(config.encoders.text_checkpoint),
                              "pretrained": True},
                     "bev": {"name": str(config.encoders.bev), "checkpoint": str(config.encoders.bev_checkpoint),
                             "pretrained": str(config.encoders.bev) != "cnn"}},
        "seeds": {"config": int(config.seed), "evaluate": int(ev.seed), "cases": [c["seed"] for c in cases]},
        "commit": git_commit(),
        "mitsuba_variant": select_variant(None),  # what rendered the BEVs (the same pixels on every variant)
        "manifest": {"version": manifest["version"], "hash": manifest["hash"], "num_cases": len(cases)},
        "fps": fps, "table1": rows, "table2": table2, "notes": notes,
    }
    write_report(report, pathlib.Path(out) if out else w / layout.REPORT_JSON)
    return report
