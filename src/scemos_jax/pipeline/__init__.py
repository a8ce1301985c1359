"""`scemos pipeline`: every stage of SceMoS in order in one workdir, each resumable and skipped when
done (scemos_jax/workdir.py: the folders; scemos_jax/model_configs.py: the per-model configs; markers.py: stage markers;
stages.py: the stages and `run_pipeline`). See docs/pipeline_stages.md."""

from scemos_jax.pipeline.stages import STAGE_NAMES, plan_stages, run_pipeline

__all__ = ["STAGE_NAMES", "plan_stages", "run_pipeline"]
