"""Training: the train state, optimiser, sharding, checkpoints, logs, the shared loop and one task per model.

Entry point: `scemos_jax.train.loop.train(config, workdir, task)`; tasks come from
`scemos_jax.train.tasks.get_task(config)`.
"""
