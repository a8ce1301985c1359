"""`scemos evaluate`: run every manifest case through each method and score it (docs/evaluation.md).

Rows of Table 1: "SceMoS" (W's models, scene read online from the generated motion; the root as
`generate` gives it by default: the refiner's without goal steering, the decoded one with it),
"SceMoS without refiner" or, with steering, "SceMoS with refiner" (the same samples with the other
root), "ground truth" (the
test motion of each case: the reference row), "teacher-forced GT tokens" (the decoder, and the
refiner where the default root is its, fed the tokenizer's codes of the test motion, open loop), "A1" (the
scene-agnostic baseline, when W/baselines/a1 is trained), "SceMoS, BEV shuffled" (each case
planned with another case's BEV) and, for a planner with a goal input, "SceMoS, oracle goal" (the
same planner told the true end of the case's annotation instead of its goal head's estimate;
"SceMoS, no steering": the same cases and seeds with goal steering off, generate/steering.py;
"SceMoS, one candidate", where generate.candidates > 1: each motion sampled once, no choice among
candidates, generate/candidates.py;
`goal_head` reports that head's error at the first capture against chance). The sampled rows run `evaluate.seeds` times (paired seeds);
Table 1 holds the first, the strata (navigation, at target, in place) all of them, with bootstrap
intervals and the paired difference SceMoS − shuffled BEV. Table 2: reconstruction of each
trained tokenizer. The models (and the tokenizer's tokens) are read at the checkpoint `which` names
("latest" or "best"); the evaluator, the yardstick of FID and the text-to-motion metrics, always at its
newest, so reports of either choice share one scale. The report records every checkpoint read.
The models come from a source (evaluate/sources.py): a pipeline workdir, or exported weights
(`evaluate_exported`: no stored tokens, so no teacher-forced row and no Table 2).
"""

from __future__ import annotations

import pathlib
from typing import Callable

import numpy as np
from tqdm import tqdm

from scemos_jax.evaluate import case_scores, metrics, text_motion
from scemos_jax.evaluate.cases import annotation_end, contact_spec, goal_spec, on_target_spec
from scemos_jax.evaluate.manifest import manifest_for
from scemos_jax.evaluate.report import write_report
from scemos_jax import workdir as layout
from scemos_jax.provenance import git_commit
from scemos_jax.scene.mitsuba_variant import select_variant

TABLE1_METRICS = ("fid", "diversity", "pfc", "foot_skate", "contact", "goal_reach", "on_target",
                  "penetration_mean_cm", "penetration_max_cm", "collision_share")
SCEMOS, SHUFFLED, TEACHER = "SceMoS", "SceMoS, BEV shuffled", "teacher-forced GT tokens"
ORACLE = "SceMoS, oracle goal"
UNSTEERED = "SceMoS, no steering"
UNPROJECTED = "SceMoS, no scene projection"
ONE_CANDIDATE = "SceMoS, one candidate"


class SceneCache:
    """Dataset scenes, their voxel SDFs (once per scene id) and each case's metric inputs (once per
    case id)."""

    def __init__(self, ds, voxel: float):
        self.ds, self.voxel, self._sdf, self._inputs = ds, float(voxel), {}, {}

    def inputs(self, case: dict) -> dict:
        """{"goal", "contact", "on_target"}: the case's specs (cases.py), each None when it has none."""
        if case["id"] not in self._inputs:
            scene = self.ds.scene(case["scene"])
            self._inputs[case["id"]] = {"goal": goal_spec(scene, case), "contact": contact_spec(scene, case),
                                        "on_target": on_target_spec(scene, case)}
        return self._inputs[case["id"]]

    def sdf(self, scene_id: str):
        from scemos_jax.scene.sdf import VoxelSDF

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


def teacher_cases(ds, cases: list, store, fps: float, frames_per_token: int) -> tuple[list, list]:
    """(cases, tokens): each case started at the ground-truth root and heading where the token
    holding its first frame begins (≤ 3 model frames earlier), and the tokenizer's codes of its
    test motion from there (int32 (frames / 4,), the last
    code repeated where the sequence's codes run out). store: the tokenizer's TokenStore."""
    from scemos_jax.features.planner_samples import annotation_tokens
    from scemos_jax.motion.heading import body_heading

    out, tokens = [], []
    for c in cases:
        seq = ds.sequence(c["sequence"])
        codes = store.sequence_codes(c["sequence"])
        t0, _ = annotation_tokens(c["capture"][0], c["capture"][1], seq.fps, fps, frames_per_token, len(codes))
        n = -(-int(c["frames"]) // frames_per_token)
        take = np.asarray(codes[t0:t0 + n], np.int32)
        tokens.append(np.concatenate([take, np.full(n - len(take), take[-1], np.int32)]))
        joints = np.asarray(seq.joints, np.float64)
        k = min(len(joints) - 1, int(round(t0 * frames_per_token * seq.fps / fps)))  # capture frame of token t0
        out.append(dict(c, start=[float(joints[k, 0, 0]), float(joints[k, 0, 2])],
                        yaw=float(np.asarray(body_heading(joints))[k])))
    return out, tokens


def generate_cases(models, ds, cases: list, gen_cfg, progress: bool, bev_scenes=None,
                   other_root: list | None = None, teacher: list | None = None, goals: list | None = None,
                   first_goals: list | None = None, unprojected: list | None = None) -> list[np.ndarray]:
    """Generated world joints (T, 22, 3) per case, in batches of gen_cfg.batch; a batch's sampling
    seed is the seed of its first case, its frame budget the longest case's. The root is what
    `generate` gives by default (the refiner's without goal steering, the decoded one with it:
    api.default_refine); `other_root`, when a list, receives the same motions with the other one
    (the SceMoS row's "without refiner" / "with refiner" twin); `teacher`,
    per case the tokens to decode instead of the planner's samples (teacher_cases); `goals`, per
    case the world (x, z) goal of a goal-input planner (the oracle row); `first_goals`, when a list,
    receives the world (x, z) goal each motion was given at its first capture; `unprojected`, when
    a list, receives the motions before the scene projection (joints - shift)."""
    from scemos_jax.generate import Ablations, generate
    from scemos_jax.generate.api import default_refine

    batch = max(1, int(gen_cfg.get("batch", 8)))
    steer = float(gen_cfg.get("steer", 0.0))  # configs from before goal steering: none
    refined_first = default_refine(steer)
    out = []
    bar = tqdm(total=len(cases), desc="generate", unit="case", disable=not progress)
    for b0 in range(0, len(cases), batch):
        group = cases[b0:b0 + batch]
        scenes = [ds.scene(c["scene"]) for c in group]
        kwargs = dict(starts=np.array([c["start"] for c in group]), yaws=np.array([c["yaw"] for c in group]),
                      frames=max(c["frames"] for c in group), seed=int(group[0]["seed"]),
                      cfg_scale=float(gen_cfg.cfg_scale), temperature=float(gen_cfg.temperature),
                      top_k=int(gen_cfg.top_k), greedy=bool(gen_cfg.greedy),
                      bev_every=int(gen_cfg.bev_every) or None, steer=steer,
                      approach=bool(gen_cfg.get("approach", True)), settle=bool(gen_cfg.get("settle", True)),
                      project=bool(gen_cfg.get("project", True)),
                      candidates=1 if teacher is not None else int(gen_cfg.get("candidates", 1)),
                      refine=True if other_root is not None else refined_first)
        ablations = {}
        if bev_scenes is not None:
            ablations["bev_scenes"] = [ds.scene(bev_scenes[b0 + i]) for i in range(len(group))]
        if teacher is not None:
            rows = teacher[b0:b0 + batch]
            n = max(len(t) for t in rows)
            ablations["teacher_tokens"] = np.stack([np.pad(t, (0, n - len(t)), mode="edge") for t in rows])
        kwargs["ablations"] = Ablations(**ablations)
        if goals is not None:
            kwargs["goal_targets"] = np.asarray(goals[b0:b0 + batch], np.float64)
        motions = generate(models, scenes, [c["instructions"] for c in group], **kwargs)
        if first_goals is not None:
            first_goals += [np.asarray(m.goals[0], np.float64) for m in motions]
        # `joints` has the root generate was asked for; when that is not the default, the default is the other
        main, twin = (("joints", "unrefined_joints") if kwargs["refine"] == refined_first
                      else ("unrefined_joints", "joints"))
        out += [np.asarray(getattr(m, main), np.float64)[:c["frames"]] for m, c in zip(motions, group)]
        if unprojected is not None:
            shift = "shift" if main == "joints" else "unrefined_shift"
            unprojected += [(np.asarray(getattr(m, main), np.float64) - np.asarray(getattr(m, shift), np.float64))
                            [:c["frames"]] for m, c in zip(motions, group)]
        if other_root is not None:
            other_root += [np.asarray(getattr(m, twin), np.float64)[:c["frames"]] for m, c in zip(motions, group)]
        bar.update(len(group))
    bar.close()
    return out


def score_cases(motions: list, cases: list, scenes: SceneCache, fps: float) -> list[dict]:
    """The scene metrics of each motion (case_scores.score_case), one per case."""
    return [case_scores.score_case(m, fps, scenes.inputs(c), scenes.sdf(c["scene"])) for m, c in zip(motions, cases)]


def text_motion_scores(emb_per_seed: list[np.ndarray], text_emb: np.ndarray | None, seed: int) -> dict:
    """R-precision (top-1/2/3), MM-Dist (first seed's motions against their texts) and MultiModality
    (motions of one case across its paired seeds; None with a single seed)."""
    if text_emb is None or len(text_emb) < 2:
        return {}
    r = text_motion.r_precision(emb_per_seed[0], text_emb, seed=seed)
    groups = [np.stack([e[i] for e in emb_per_seed]) for i in range(len(text_emb))]
    return {**{f"r_precision_{k}": v for k, v in r.items()}, "mm_dist": text_motion.mm_dist(emb_per_seed[0], text_emb),
            "multimodality": text_motion.multimodality(groups, seed=seed) if len(emb_per_seed) > 1 else None}


def score_row(motions: list, scores: list, reference_emb, embedder, fps: float, self_reference: bool = False,
              emb=None) -> dict:
    """Table 1 metrics of one method's motions (one per case) and their score_cases."""
    emb = embedder.embed(motions, fps) if emb is None else emb
    if self_reference:  # the ground-truth row: FID between its two halves (the sampling noise floor)
        fid = metrics.fid(emb[0::2], emb[1::2]) if len(emb) >= 4 else None
    else:  # a Gaussian fit needs two samples on each side
        fid = metrics.fid(emb, reference_emb) if len(emb) >= 2 and len(reference_emb) >= 2 else None
    usable = [m for m in motions if len(m) >= 3]
    scene, counts = case_scores.pooled(scores)
    return {"fid": fid, "diversity": metrics.diversity(emb, num_pairs=300, seed=0) if len(emb) >= 2 else None,
            "pfc": metrics.pfc(usable, fps), "foot_skate": metrics.foot_skate(motions, fps), **scene,
            "counts": {"cases": len(motions), **counts}}


def seeded(cases: list, k: int) -> list:
    """The cases of paired seed k: seed k of case i is its manifest seed + k · (number of cases)."""
    return [dict(c, seed=int(c["seed"]) + k * len(cases)) for c in cases] if k else cases


def goal_chance(mean: np.ndarray | None, cases: list) -> np.ndarray | None:
    """(n, 2) world (x, z): the train split's mean goal (`mean`, body frame; None: not known) placed
    at each case's start, the goal head's chance level."""
    from scemos_jax.generate.goals import world_from_body

    if mean is None:
        return None
    poses = np.array([[*c["start"], c["yaw"]] for c in cases], np.float64)
    return world_from_body(poses, np.broadcast_to(np.asarray(mean)[:2], (len(cases), 2)))


def evaluate_workdir(workdir, config, out: str | None = None, progress: bool = True,
                     log: Callable[[str], None] = print, which: str = "latest") -> dict:
    """Build (or read) W/manifest.json, score every row, write `out` (default W/report.json) + .md.
    which: "latest" | "best", the checkpoint of each model read (module docstring)."""
    from scemos_jax.evaluate.sources import WorkdirSource

    w = pathlib.Path(workdir).resolve()
    return evaluate(WorkdirSource(w, which), config, w / layout.MANIFEST, pathlib.Path(out) if out else
                    w / layout.REPORT_JSON, progress, log)


def evaluate_exported(weights_dir, config, out, progress: bool = True, log: Callable[[str], None] = print) -> dict:
    """The same report for exported weights (generate/weights.py) on config.data.root; the manifest
    is built (or read) beside the report, as `<out stem>.manifest.json`."""
    from scemos_jax.evaluate.sources import ExportedSource

    out = pathlib.Path(out)
    return evaluate(ExportedSource(weights_dir), config, out.with_name(f"{out.stem}.manifest.json"), out, progress,
                    log)


def evaluate(source, config, manifest_path: pathlib.Path, out: pathlib.Path, progress: bool = True,
             log: Callable[[str], None] = print) -> dict:
    """Score every row of `source`'s models (evaluate/sources.py) on the manifest at manifest_path
    (built there first when missing) and write the report to `out` (+ .md)."""
    from scemos_jax.dataset import open_dataset
    from scemos_jax.features.cache import dataset_identity

    root = str(config.data.root)
    ev = config.evaluate
    fps = float(config.data.fps)
    manifest = manifest_for(manifest_path, root, fps, ev.max_cases, ev.max_frames, ev.min_frames, ev.seed)
    cases = manifest["cases"]
    log(f"evaluate: {len(cases)} cases (manifest {manifest['hash'][:12]})")
    ds = open_dataset(root)
    scenes = SceneCache(ds, float(ev.get("voxel", 0.02)))
    embedder = source.embedder()
    notes = []
    runs = [seeded(cases, k) for k in range(max(1, int(ev.get("seeds", 1))))]  # paired seeds
    per_case: dict[str, list[list[dict]]] = {}  # row -> [seed][case] scene scores
    rows: dict[str, dict] = {}

    def add_row(name: str, motions_per_seed: list, self_reference: bool = False) -> None:
        per_case[name] = [score_cases(m, cases, scenes, fps) for m in motions_per_seed]
        emb = [embedder.embed(m, fps) for m in motions_per_seed]
        rows[name] = {**score_row(motions_per_seed[0], per_case[name][0], gt_emb, embedder, fps, self_reference,
                                  emb=emb[0]),
                      **text_motion_scores(emb, text_emb, int(ev.seed))}

    gt = ground_truth_motions(ds, cases, fps)
    gt_emb = embedder.embed(gt, fps)
    models = source.models()
    # The evaluator embeds a motion's first window, which the case's first instruction describes.
    text_emb = embedder.embed_texts([c["instructions"][0] for c in cases], models.text_encoder)
    add_row("ground truth", [gt], self_reference=True)
    goal_input = bool(models.planner.goal_input)
    sampled, other, raw, head_goals = [], [], [], [] if goal_input else None
    for k, run in enumerate(runs):
        other.append([])
        raw.append([])
        sampled.append(generate_cases(models, ds, run, config.generate, progress, other_root=other[-1],
                                      first_goals=head_goals if k == 0 else None, unprojected=raw[-1]))
    add_row(SCEMOS, sampled)
    if bool(config.generate.get("project", True)):  # the same samples before the scene projection
        add_row(UNPROJECTED, raw)
    steer = float(config.generate.get("steer", 0.0))
    if bool(ev.get("without_refiner", True)) and models.refiner is not None:
        # The same samples with the other root: what the refiner changes, and nothing else.
        from scemos_jax.generate.api import default_refine

        add_row("SceMoS without refiner" if default_refine(steer) else "SceMoS with refiner", other)
    if int(config.generate.get("candidates", 1)) > 1 and bool(ev.get("one_candidate", True)):
        # The same cases and seeds, each motion sampled once: what choosing among candidates adds.
        single = config.generate.copy_and_resolve_references()
        single.candidates = 1
        add_row(ONE_CANDIDATE, [generate_cases(models, ds, run, single, progress) for run in runs])
    if steer > 0 and bool(ev.get("unsteered", True)):
        # The same cases and seeds with the planner alone choosing every token (steer 0).
        plain = config.generate.copy_and_resolve_references()
        plain.steer = 0.0
        add_row(UNSTEERED, [generate_cases(models, ds, run, plain, progress) for run in runs])
    store = source.token_store(notes) if bool(ev.get("teacher_forced", True)) else None
    if store is not None:
        missing = sorted({c["sequence"] for c in cases} - set(store.by_id))
        if missing:
            notes.append(f"teacher-forced row not run: the tokenizer's tokens lack {len(missing)} test sequences")
        else:  # deterministic (no sampling): one pass
            t_cases, t_tokens = teacher_cases(ds, cases, store, fps, int(models.tokenizer.frames_per_token))
            add_row(TEACHER, [generate_cases(models, ds, t_cases, config.generate, progress, teacher=t_tokens)])
    if bool(ev.get("shuffled_bev", True)):
        perm = np.random.default_rng(int(ev.seed)).permutation(len(cases))
        perm = np.roll(np.arange(len(cases)), 1) if len(cases) > 1 and (perm == np.arange(len(cases))).any() else perm
        bev = [cases[int(j)]["scene"] for j in perm]
        add_row(SHUFFLED, [generate_cases(models, ds, run, config.generate, progress, bev_scenes=bev) for run in runs])
    ends = [annotation_end(ds, c) for c in cases] if goal_input else None
    if goal_input and bool(ev.get("oracle_goal", True)):
        add_row(ORACLE, [generate_cases(models, ds, run, config.generate, progress, goals=ends) for run in runs])
    a1_models = source.a1_models()
    if a1_models is not None:
        add_row("A1 (scene-agnostic tokenizer)",
                [generate_cases(a1_models, ds, run, config.generate, progress) for run in runs])
    counts = manifest["counts"]
    if counts["target_kept"] < counts["target"]:
        notes.append(f"evaluate.max_cases={ev.max_cases} left out {counts['target'] - counts['target_kept']} of "
                     f"{counts['target']} navigation / at-target cases")
    strata = [c["stratum"] for c in cases]
    paired = {f"{a} − {b}": case_scores.paired(per_case[a], per_case[b], strata, int(ev.seed))
              for a, b in ((SCEMOS, SHUFFLED), (ORACLE, SCEMOS), (SCEMOS, UNSTEERED), (SCEMOS, UNPROJECTED),
                           (SCEMOS, ONE_CANDIDATE))
              if a in per_case and b in per_case}
    goal_head = {}
    if goal_input:  # the first capture's estimate is made before any token is sampled: the same every seed
        chance = goal_chance(source.goal_mean(notes), cases)
        goal_head = case_scores.goal_head_strata(head_goals, ends, chance, strata, int(ev.seed))

    table2 = source.table2(config, scenes.sdf, notes)

    report = {
        "dataset": {"root": str(pathlib.Path(root).resolve()), "identity": dataset_identity(root), "name": ds.name,
                    "source": ds.source, "split": "test"},
        "encoders": {"text": {"name": str(config.encoders.text), "checkpoint": str(config.encoders.text_checkpoint),
                              "pretrained": True},
                     "bev": {"name": str(config.encoders.bev), "checkpoint": str(config.encoders.bev_checkpoint),
                             "pretrained": str(config.encoders.bev) != "cnn"}},
        "seeds": {"config": int(config.seed), "evaluate": int(ev.seed), "cases": [c["seed"] for c in cases],
                  "paired": len(runs)},
        "commit": git_commit(),
        "models": source.description,
        "checkpoints": source.checkpoints(),
        "mitsuba_variant": select_variant(None),  # what rendered the BEVs (the same pixels on every variant)
        "manifest": {"version": manifest["version"], "hash": manifest["hash"], "num_cases": len(cases),
                     "counts": counts},
        "fps": fps, "table1": rows, "strata": case_scores.stratified(per_case, strata, int(ev.seed)),
        "on_target_by_action": case_scores.on_target_by_action(per_case, strata, [c["action"] for c in cases],
                                                               int(ev.seed)),
        "paired": paired, "goal_head": goal_head, "table2": table2, "notes": notes,
    }
    write_report(report, pathlib.Path(out))
    return report
