"""The planner's goal head: its cells are the overhead view's pixels in the body frame of the span
goals, it decodes what it scores, and it learns to find a coloured object the text names."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
import trimesh

from scemos_jax.features.planner_samples import span_goal
from scemos_jax.models.goal_locator import GoalLocator, cell_goal, decode_goal, goal_cell, square_symmetry
from scemos_jax.models.losses import goal_head_loss
from scemos_jax.scene.overhead import OverheadRenderer

SIZE, EXTENT = 32, 8.0


def _box(center, extents, rgb):
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(center)
    mesh.visual.face_colors = np.tile(np.r_[np.asarray(rgb) * 255, 255].astype(np.uint8), (len(mesh.faces), 1))
    return mesh


def test_cells_round_trip_and_clip_to_the_view():
    goals = jnp.array([[0.3, 2.2], [-3.9, -3.9], [1.0, 0.0], [0.0, 0.0]])
    cell, offset = goal_cell(goals, 16, EXTENT)
    np.testing.assert_allclose(np.asarray(cell_goal(cell, offset, 16, EXTENT)), np.asarray(goals), atol=1e-5)
    assert (np.abs(np.asarray(offset)) <= 0.5 + 1e-6).all()
    far, far_offset = goal_cell(jnp.array([[0.0, 30.0]]), 16, EXTENT)  # 30 m ahead: the top row
    assert int(far[0]) // 16 == 0 and float(far_offset[0, 0]) < -0.5


@pytest.mark.parametrize("yaw", [0.0, 0.9, -2.4])
def test_a_goal_cell_is_where_the_overhead_view_shows_that_place(yaw):
    # A red block at a world place; the span goal of walking there from a turned start, put on the
    # pixel grid by goal_cell, must land on the block's pixels in the view rendered at that start.
    start, block = np.array([0.4, -0.6]), np.array([1.7, 1.1])
    scene = trimesh.util.concatenate([_box((0, -0.05, 0), (12, 0.1, 12), (0.5, 0.5, 0.5)),
                                      _box((block[0], 0.5, block[1]), (0.5, 1.0, 0.5), (0.9, 0.1, 0.1))])
    img = OverheadRenderer(scene, size=SIZE, extent=EXTENT, spp=1).render(start, yaw).astype(int)
    red = (img[..., 0] > 120) & (img[..., 1] < 60)
    rows, cols = np.nonzero(red)
    assert len(rows) >= 2
    root = np.array([[start[0], start[1], yaw], [block[0], block[1], 0.0]])
    goal = span_goal(root, 0, 1, 10.0)
    cell, _ = goal_cell(jnp.asarray(goal[None, :2]), SIZE, EXTENT)
    r, c = divmod(int(cell[0]), SIZE)
    assert abs(r - rows.mean()) <= 1.0 and abs(c - cols.mean()) <= 1.0, (r, c, rows.mean(), cols.mean())


def test_decode_takes_the_best_cell_and_its_offset():
    logits = jnp.full((1, 16), -5.0).at[0, 6].set(3.0)  # a 4x4 grid, cell (1, 2)
    offset = jnp.zeros((1, 16, 2)).at[0, 6].set(jnp.array([0.25, -0.25]))
    goal = decode_goal({"logits": logits, "offset": offset, "seconds": jnp.array([4.0])}, 8.0)
    # row 1.75 of 4 -> forward 4 - 1.75·2 = 0.5 m; column 2.25 -> left 4 - 2.25·2 = -0.5 m
    np.testing.assert_allclose(np.asarray(goal), [[-0.5, 0.5, 4.0]], atol=1e-6)


def test_the_head_learns_to_find_the_object_the_text_names():
    # Two coloured squares at random places; the "text" says which colour. A head that ignores the
    # text can do no better than half right; this one must learn to read the text.
    rng = np.random.default_rng(0)
    n, size = 32, 8
    images = np.zeros((n, size, size, 3), np.float32)
    text = np.zeros((n, 1, 2), np.float32)
    goals = np.zeros((n, 3), np.float32)
    for i in range(n):
        cells = rng.choice(size * size, 2, replace=False)
        for k, cidx in enumerate(cells):
            r, c = divmod(int(cidx), size)
            images[i, r, c, k] = 1.0
        want = int(rng.integers(2))
        text[i, 0, want] = 1.0
        r, c = divmod(int(cells[want]), size)
        goals[i, :2] = np.asarray(cell_goal(jnp.array([r * size + c]), jnp.zeros((1, 2)), size, EXTENT))[0]
        goals[i, 2] = 2.0
    head = GoalLocator(widths=(8, 8), grid=size)
    mask = jnp.ones((n, 1), bool)
    params = head.init(jax.random.key(0), images, text, mask)["params"]
    opt = optax.adam(1e-2)
    state = opt.init(params)

    @jax.jit
    def step(params, state):
        def loss(p):
            return goal_head_loss(head.apply({"params": p}, images, text, mask), jnp.asarray(goals), jnp.ones(n), EXTENT)
        (value, metrics), grads = jax.value_and_grad(loss, has_aux=True)(params)
        updates, state = opt.update(grads, state, params)
        return optax.apply_updates(params, updates), state, metrics

    for _ in range(100):
        params, state, metrics = step(params, state)
    assert float(metrics["goal_cell_acc"]) > 0.9, metrics
    found = decode_goal(head.apply({"params": params}, images, text, mask), EXTENT)
    assert np.median(np.linalg.norm(np.asarray(found[:, :2]) - goals[:, :2], axis=-1)) < 0.3


def test_every_symmetry_of_the_view_keeps_the_goal_on_its_pixel():
    # One lit pixel per row at the goal's cell; after each of the 8 symmetries the moved goal's cell
    # must be the lit pixel of the moved image, and the 8 images must all differ.
    size = 8
    rng = np.random.default_rng(1)
    cells = jnp.asarray(rng.choice(size * size, 8, replace=False))
    offsets = jnp.asarray(rng.uniform(-0.4, 0.4, (8, 2)), jnp.float32)
    goals = cell_goal(cells, offsets, size, EXTENT)
    images = np.zeros((8, size, size, 1), np.float32)
    images[np.arange(8), np.asarray(cells) // size, np.asarray(cells) % size, 0] = 1.0
    k = jnp.arange(8)
    moved, moved_goals = square_symmetry(jnp.asarray(images), goals, k)
    lit = np.asarray(moved[..., 0]).reshape(8, -1).argmax(-1)
    moved_cells, _ = goal_cell(moved_goals, size, EXTENT)
    np.testing.assert_array_equal(np.asarray(moved_cells), lit)
    same, _ = square_symmetry(jnp.asarray(images), goals, jnp.zeros(8, jnp.int32))
    np.testing.assert_array_equal(np.asarray(same), images)
    one = jnp.asarray(np.repeat(images[:1], 8, 0))
    turned, _ = square_symmetry(one, jnp.repeat(goals[:1], 8, 0), k)
    assert len({np.asarray(t).tobytes() for t in turned}) == 8
