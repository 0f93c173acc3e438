import sys

import numpy as np
import pytest

from torchrl_vaenav.evaluation.depth_maps import depth_rgb
from torchrl_vaenav.evaluation.video import (
    BAR_W,
    compose_frame,
    track_map,
    write_gif,
    write_mp4,
)
from torchrl_vaenav.sim.layouts import make_layout

RED_DOT = (230, 40, 40)


def test_compose_frame_layout():
    rgb = np.zeros((72, 178, 3), np.uint8)
    depth = np.linspace(0, 1, 72 * 178, dtype=np.float32).reshape(72, 178)
    chase = np.full((240, 320, 3), 200, np.uint8)
    layout = make_layout("train")
    track = track_map(layout, [(0.0, 0.0, 2.5)], height=432)
    with_vae = compose_frame(rgb, depth, chase, depth, track=track)
    without = compose_frame(rgb, depth, chase)
    # camera and depth panels at 2x (356 wide) with the colour bar beside them, the chase view, the track map
    assert with_vae.shape == (432, 356 + BAR_W + 576 + track.shape[1], 3) and with_vae.dtype == np.uint8
    assert without.shape == (288, 356 + BAR_W + 384, 3)
    # the true depth panel is drawn in the one depth colour map, in metres over 0..far
    assert (with_vae[300, 200] == depth_rgb(np.array([10.0 * depth[(300 - 288) // 2, 100]]), far=10.0)[0]).all()
    with pytest.raises(ValueError, match="track must be 432 rows high"):
        compose_frame(rgb, depth, chase, depth, track=track[:288])


def test_track_map_draws_the_obstacles_and_the_uav_where_they_are():
    layout = make_layout("train")
    track = track_map(layout, [(0.0, 0.0, 2.5), (5.0, 1.0, 4.0)], height=432)
    assert track.shape == (432, 122, 3)
    scale = (432 - 18) / 38.5  # px per m over x in [-1, 37.5], 14 px of header and 4 of margin
    row = round(432 - 4 - (5.0 + 1.0) * scale)
    # the UAV's dot at x = 5 m: from above at y = 1 m (left of the centre line), from the side at z = 4 m
    assert tuple(track[row, round(4 + 1.5 * scale)]) == RED_DOT
    assert tuple(track[row, round(4 + 54 + 6 + 4.0 * scale)]) == RED_DOT
    # O1 (a full-height pillar, y in [-0.6, 0.6]) in its own colour at x = 3 m, on the centre line from above
    o1 = tuple(round(255 * c) for c in layout.obstacles[0].colour[:3])
    assert tuple(track[round(432 - 4 - 4.0 * scale), 4 + 27]) == o1
    with pytest.raises(ValueError, match="a track map needs at least 95 pixels of height"):
        track_map(layout, [], height=60)


def test_write_mp4_and_gif(tmp_path):
    imageio = pytest.importorskip("imageio.v3")
    frames = [np.full((32, 48, 3), 40 * k, np.uint8) for k in range(5)]
    mp4 = write_mp4(frames, tmp_path / "f.mp4", fps=5)
    video = imageio.imread(mp4, plugin="FFMPEG", index=None)
    assert video.shape == (5, 32, 48, 3)
    assert abs(int(video[4].mean()) - 160) < 4  # the frames in order (lossy, nearly exact on flat colours)
    gif = write_gif(frames, tmp_path / "f.gif", fps=5)
    assert imageio.imread(gif, index=None).shape[:3] == (5, 32, 48)
    with pytest.raises(ValueError, match="H.264 needs an even frame size, got 31 x 48"):
        write_mp4([f[:31] for f in frames], tmp_path / "odd.mp4", fps=5)
    with pytest.raises(ValueError, match="no frames to write"):
        write_gif([], tmp_path / "none.gif", fps=5)


def test_a_missing_mp4_writer_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if imageio-ffmpeg were not installed
    with pytest.raises(ImportError, match=r'imageio_ffmpeg is missing\): pip install "torchrl_vaenav\[video\]"'):
        write_mp4([np.zeros((2, 2, 3), np.uint8)], tmp_path / "f.mp4", fps=5)
    assert not (tmp_path / "f.mp4").exists()
