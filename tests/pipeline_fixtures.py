"""A small dataset with sequences long enough for 80-frame windows at 10 fps, and tiny configs
pointing at it (shared by tests/test_pipeline*.py, test_prepare.py, test_tokenize.py)."""

from __future__ import annotations

import numpy as np

from conftest import box_scene, walking_joints
from scemos_jax import configs
from scemos_jax.dataset import Annotation, DatasetWriter

# (id, scene, start xz, end xz, capture frames, fps, annotations (start, end, text, action))
SEQUENCES = [
    ("a_long", "room_a", (4.5, 0.4), (0.6, 3.6), 330, 30.0,
     [(0, 150, "walk to the blue sofa", "walk"), (150, 330, "keep walking past the step", "walk")]),
    ("a_mid", "room_a", (0.5, 0.5), (4.5, 3.5), 300, 30.0, [(0, 300, "cross the room", "walk")]),
    ("a_turn", "room_a", (4.0, 3.5), (1.0, 0.5), 280, 30.0,
     [(0, 90, "walk away from the sofa", "walk"), (90, 280, "walk to the low grey step", "walk")]),
    ("a_short", "room_a", (2.0, 2.0), (2.5, 2.2), 60, 30.0, [(0, 60, "stand still", "idle")]),
    ("b_walk", "room_b", (1.0, 2.0), (4.5, 2.8), 300, 30.0, [(0, 300, "walk past the brown table", "walk")]),
    ("c_walk", "room_c", (4.5, 3.5), (2.0, 0.5), 200, 20.0, [(0, 200, "walk away from the sofa", "walk")]),
]


def write_long_dataset(path):
    mesh, objects, room = box_scene()
    with DatasetWriter(path, name="long", source="hand-made", info={"seed": 1}) as w:
        for scene_id, split in (("room_a", "train"), ("room_b", "val"), ("room_c", "test")):
            w.add_scene(scene_id, mesh, objects, split, room=room)
        for sid, scene, a, b, frames, fps, notes in SEQUENCES:
            w.add_sequence(sid, scene, walking_joints(a, b, frames, fps), fps,
                           [Annotation(s, e, t, act, None) for s, e, t, act in notes])
    return str(path)


def tiny_config(task: str, root: str, *overrides: str):
    return configs.load_config(f"experiments/{task}.py:tiny", [f"--config.data.root={root}", *overrides])


def save_untrained_tokenizer(config, workdir):
    """A tokenizer workdir with one checkpoint of freshly initialised variables (no training)."""
    import jax

    from scemos_jax.train import input_pipeline
    from scemos_jax.train.checkpoint import Checkpointer
    from scemos_jax.train.optim import make_optimizer
    from scemos_jax.train.state import create_state
    from scemos_jax.train.tasks import get_task

    task = get_task(config)
    data = input_pipeline.make_train_iterator(config, "tokenizer", 2, 0, 1)
    batch = next(data)
    tx = make_optimizer(config.optimizer, int(config.total_steps))
    # Random variables of the model's shapes: compiling the real init takes ~20 s on this CPU, and
    # these tests check the storage and alignment of codes, not what a trained tokenizer learned.
    shapes = jax.eval_shape(task.init_variables, jax.random.PRNGKey(0), batch)
    rng = np.random.default_rng(0)
    variables = jax.tree.map(lambda s: (0.1 * rng.standard_normal(s.shape)).astype(s.dtype), shapes)
    state = create_state(variables, tx, 0)
    configs.save_config(config, workdir)
    ckpt = Checkpointer(workdir, 2)
    ckpt.save(state, data, configs.config_to_json(config))
    ckpt.close()
    return str(workdir), state
