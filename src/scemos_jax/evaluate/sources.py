"""What an evaluation scores (evaluate/runner.py): the trained models of a pipeline workdir, or those
of a folder `scemos export-weights` wrote (generate/weights.py). A source gives the models, the
evaluator, the A1 baseline, the planner's train-split mean goal, and where it has them the
tokenizer's stored tokens (the teacher-forced row) and reconstructions (Table 2); what it lacks is
said in the report's notes."""

from __future__ import annotations

import pathlib

import numpy as np

from scemos_jax import workdir as layout


class WorkdirSource:
    """Pipeline workdir W, each model at its checkpoint `which` ("latest" | "best"); the evaluator
    always at its newest, so reports of either choice share one scale."""

    def __init__(self, workdir, which: str = "latest"):
        self.w, self.which = pathlib.Path(workdir).resolve(), which
        self.description = {"workdir": str(self.w), "weights": None}

    def models(self):
        from scemos_jax.generate import load_models

        return load_models(self.w, which=self.which)

    def a1_models(self):
        from scemos_jax.generate import load_models

        a1 = layout.baseline_dir(self.w)
        return load_models(a1, which=self.which) if (a1 / layout.PLANNER / "checkpoints").is_dir() else None

    def embedder(self):
        from scemos_jax.evaluate.embed import MotionEmbedder
        from scemos_jax.motion.normalize import load_stats

        return MotionEmbedder(self.w / layout.EVALUATOR, load_stats(self.w / layout.STATS))

    def goal_mean(self, notes: list) -> np.ndarray | None:
        """(3,) the planner's train-split mean goal (train.task_planner.train_goal_mean), or None and a note."""
        from scemos_jax import configs
        from scemos_jax.errors import ScemosError
        from scemos_jax.train.task_planner import train_goal_mean

        try:
            return train_goal_mean(configs.config_from_workdir(self.w / layout.PLANNER))
        except ScemosError as exc:
            notes.append(f"goal head chance level not measured: {exc}")
            return None

    def token_store(self, notes: list):
        from scemos_jax.features.token_store import TokenStore
        from scemos_jax.train.tokens import tokens_dir

        return TokenStore(tokens_dir(str(self.w / layout.TOKENIZER), which=self.which))

    def table2(self, config, scene_sdf, notes: list) -> dict:
        """Table 2 rows: each trained tokenizer's reconstruction of the test split."""
        from scemos_jax.evaluate.reconstruction import reconstruction_row
        from scemos_jax import model_configs

        out = {}
        tok_cfg = model_configs.model_config(config, "tokenizer", self.w)
        out["SceMoS tokenizer (height map)"] = reconstruction_row(tok_cfg, str(self.w / layout.TOKENIZER), scene_sdf,
                                                                  which=self.which)
        a1 = layout.baseline_dir(self.w)
        if (a1 / layout.TOKENIZER / "tokens").is_dir():
            a1_cfg = model_configs.model_config(config, "a1_tokenizer", self.w)
            out["A1 (scene-agnostic)"] = reconstruction_row(a1_cfg, str(a1 / layout.TOKENIZER), scene_sdf,
                                                            which=self.which)
        return out

    def checkpoints(self) -> dict:
        """{"which", and per model folder of W that holds checkpoints (relative path): the id
        (step<S>-<digest12>) of the checkpoint the evaluation reads}."""
        from scemos_jax.features.token_store import checkpoint_id
        from scemos_jax.train.checkpoint import checkpoint_identity

        a1 = layout.baseline_dir(self.w).relative_to(self.w)
        reads = [(layout.TOKENIZER, self.which), (layout.PLANNER, self.which), (layout.REFINER, self.which),
                 (layout.EVALUATOR, "latest")] + [(str(a1 / n), self.which) for n in (layout.TOKENIZER, layout.PLANNER,
                                                                                   layout.REFINER)]
        out = {"which": self.which}
        for folder, how in reads:
            if (self.w / folder / "checkpoints").is_dir():
                out[folder] = checkpoint_id(*checkpoint_identity(self.w / folder, how))
        return out


class ExportedSource:
    """A folder `scemos export-weights` wrote (or a shipped release): every file's SHA-256 checked.
    It holds no tokens, so the teacher-forced row and Table 2 are left out (with a note)."""

    def __init__(self, folder):
        from scemos_jax.generate.weights import Export

        self.export = Export(folder)
        self.description = {"workdir": None, "weights": str(self.export.folder.resolve()),
                            "commit": self.export.info.get("commit"), "dtype": self.export.info.get("dtype")}

    def models(self):
        from scemos_jax.generate import load_exported

        return load_exported(self.export.folder)

    def a1_models(self):
        from scemos_jax.generate import load_exported
        from scemos_jax.generate.weights import A1

        return load_exported(self.export.folder, part=A1) if self.export.has(f"{A1}/{layout.PLANNER}.json") else None

    def embedder(self):
        from scemos_jax.evaluate.embed import MotionEmbedder

        _, config, variables = self.export.model(layout.EVALUATOR)
        return MotionEmbedder.from_variables(config, variables, self.export.stats())

    def goal_mean(self, notes: list) -> np.ndarray | None:
        import json

        mean = json.loads(self.export.read(f"{layout.PLANNER}.json")).get("train_goal_mean")
        if mean is None:
            notes.append("goal head chance level not measured: the export records no train-split mean goal")
            return None
        return np.asarray(mean, np.float32)

    def token_store(self, notes: list):
        notes.append("teacher-forced row not run: exported weights hold no tokenizer tokens")
        return None

    def table2(self, config, scene_sdf, notes: list) -> dict:
        notes.append("Table 2 not computed: exported weights hold no stored reconstructions (scemos tokenize)")
        return {}

    def checkpoints(self) -> dict:
        import json

        from scemos_jax.features.token_store import checkpoint_id
        from scemos_jax.generate.weights import A1, MODELS

        out = {"which": self.export.info.get("checkpoint")}
        for name in [*MODELS, *(f"{A1}/{m}" for m in MODELS)]:
            if self.export.has(f"{name}.json"):
                meta = json.loads(self.export.read(f"{name}.json"))["checkpoint"]
                out[name] = checkpoint_id(int(meta["step"]), str(meta["digest"]))
        return out
