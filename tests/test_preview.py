"""`scemos preview` and the viz drawing helpers: frame counts, content, orientation, errors."""

from __future__ import annotations

import os
import pathlib

import imageio.v3 as iio
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from conftest import box_scene, walking_joints
from scemos_jax.cli import main
from scemos_jax.dataset import Annotation
from scemos_jax.viz.preview import MotionFigure, annotation_text, output_frame_indices, render_motion_strip
from scemos_jax.viz.scene_drawing import draw_scene_top
from scemos_jax.viz.skeleton_drawing import heading, to_plot3d


def test_output_frame_indices_resample_and_limit():
    np.testing.assert_array_equal(output_frame_indices(20, 20.0, 10.0), np.arange(0, 20, 2))
    np.testing.assert_array_equal(output_frame_indices(5, 10.0, 30.0), np.rint(np.arange(13) / 3).astype(int))
    np.testing.assert_array_equal(output_frame_indices(60, 30.0, 30.0, max_seconds=0.5), np.arange(16))
    assert len(output_frame_indices(1, 30.0, 30.0)) == 1


def test_annotation_text_follows_the_frame():
    anns = [Annotation(0, 10, "walk to the sofa", "walk", 0), Annotation(8, 20, "sit down", "sit", 0)]
    assert annotation_text(anns, 3) == "[walk] walk to the sofa"
    assert annotation_text(anns, 9) == "[walk] walk to the sofa  /  [sit] sit down"
    assert annotation_text(anns, 25) == ""


def test_plot3d_map_keeps_handedness_and_heading_matches_convention():
    # The map (x, y, z) -> (x, -z, y) is a proper rotation: determinant +1.
    m = np.stack([to_plot3d(e) for e in np.eye(3)], axis=1)
    assert np.isclose(np.linalg.det(m), 1.0)
    j = walking_joints((0, 0), (3, 0), 5)  # walking along +x: yaw pi/2, forward (1, 0)
    np.testing.assert_allclose(heading(j[0]), [1.0, 0.0], atol=1e-6)
    j = walking_joints((0, 0), (0, 3), 5)  # along +z: yaw 0
    np.testing.assert_allclose(heading(j[0]), [0.0, 1.0], atol=1e-6)


def test_top_view_is_a_true_top_view():
    mesh, objects, _ = box_scene()
    fig = Figure(figsize=(4, 3), dpi=50)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_scene_top(ax, mesh, objects)
    fig.canvas.draw()
    (x0, y0), (x1, y1) = ax.transData.transform([(1.0, 1.0), (3.0, 3.0)])
    assert x1 > x0  # +x to the right
    assert y1 < y0  # +z down the screen (display y grows upwards)
    labels = {t.get_text() for t in ax.texts}
    assert labels == {"blue sofa", "brown table", "low grey step"}


def _frames(path):
    return iio.imread(path, index=None)


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_preview_writes_a_video_with_the_right_frames(tiny_dataset, tmp_path, suffix, capsys):
    out = str(tmp_path / f"c_walk{suffix}")
    # c_walk: 20 frames at 20 fps -> 10 frames at 10 fps.
    assert main(["preview", tiny_dataset, "--sequence", "c_walk", "--out", out, "--fps", "10",
                 "--size", "192x96"]) == 0
    assert "10 frames" in capsys.readouterr().out
    frames = _frames(out)
    assert frames.shape == (10, 96, 192, 3)
    first, last = frames[0].astype(float), frames[-1].astype(float)
    assert first.std() > 10  # not a blank image
    assert np.abs(first - last).mean() > 0.5  # the character moved
    # The blue sofa's colour (0.15, 0.3, 0.8) appears in the top view.
    blue = (frames[0][..., 2] > 150) & (frames[0][..., 0] < 90)
    assert blue.sum() > 20
    assert sorted(os.listdir(tmp_path)) == [os.path.basename(out)]  # no temp files left
    # The file is now the user's: a second preview to it needs --overwrite.
    before = pathlib.Path(out).read_bytes()
    assert main(["preview", tiny_dataset, "--sequence", "c_walk", "--out", out, "--fps", "10",
                 "--size", "192x96"]) == 2
    assert "--overwrite" in capsys.readouterr().err and pathlib.Path(out).read_bytes() == before


def test_a_strip_tiles_the_figure_at_the_chosen_frames(tmp_path):
    joints, fps = walking_joints((1.0, 1.0), (3.0, 2.5), 40, fps=20.0), 20.0
    mesh, objects, _ = box_scene()
    out = tmp_path / "strip.png"
    got = render_motion_strip(joints, fps, str(out), seconds=[0.0, 1.0, 5.0], columns=2, size=(192, 96),
                              mesh=mesh, objects=objects)
    assert got["frames"] == [0, 20, 39]  # 5 s is past the end: the last frame
    img = iio.imread(out)[..., :3]
    assert img.shape == (2 * 96, 2 * 192, 3)  # 3 tiles on a 2 x 2 grid, the fourth left blank
    fig = MotionFigure(joints, fps, size=(192, 96), mesh=mesh, objects=objects)
    assert np.array_equal(img[:96, 192:], fig.frame(20))  # the tile is the video's frame, pixel for pixel
    assert not np.array_equal(img[:96, :192], img[:96, 192:])  # the body moved between them
    assert (img[96:, 192:] == 255).all()
    assert sorted(os.listdir(tmp_path)) == ["strip.png"]  # written atomically, no temp file left


def test_preview_max_seconds(tiny_dataset, tmp_path):
    out = str(tmp_path / "a.gif")
    assert main(["preview", tiny_dataset, "--sequence", "a_walk", "--out", out, "--fps", "10",
                 "--max-seconds", "0.45", "--size", "128x64"]) == 0
    assert _frames(out).shape[0] == 5  # t = 0, 0.1, 0.2, 0.3, 0.4 s


@pytest.mark.parametrize("argv, message", [
    (["--sequence", "nope", "--out", "x.mp4"], "no sequence 'nope'"),
    (["--sequence", "c_walk", "--out", "x.avi"], "must end in .mp4 or .gif"),
    (["--sequence", "c_walk", "--out", "x.mp4", "--size", "big"], "--size must look like"),
])
def test_preview_errors_are_clear(tiny_dataset, tmp_path, argv, message, capsys):
    argv = [a if not a.startswith("x.") else str(tmp_path / a) for a in argv]
    assert main(["preview", tiny_dataset] + argv) == 2
    assert message in capsys.readouterr().err
    assert os.listdir(tmp_path) == []
