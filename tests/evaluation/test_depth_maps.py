import matplotlib
import numpy as np
import pytest
import torch
from PIL import Image
from tensordict import TensorDict

from torchrl_vaenav import keys
from torchrl_vaenav.evaluation.depth import depth_error_by_obstacle, depth_figure
from torchrl_vaenav.evaluation.depth_maps import DEPTH_CMAP, depth_bar_image, depth_rgb
from torchrl_vaenav.models import ConvVAE


def test_depth_rgb_spans_zero_to_far_and_clips():
    cmap = matplotlib.colormaps[DEPTH_CMAP]
    rgb = depth_rgb(np.array([[0.0, 5.0, 10.0, 25.0, -1.0]]), far=10.0)
    assert rgb.shape == (1, 5, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == (255 * np.array(cmap(0.0)[:3])).round().astype(int).tolist()
    assert rgb[0, 2].tolist() == (255 * np.array(cmap(1.0)[:3])).round().astype(int).tolist()
    assert rgb[0, 0].sum() > rgb[0, 1].sum() > rgb[0, 2].sum()  # near is bright, the far plane dark
    assert (rgb[0, 3] == rgb[0, 2]).all() and (rgb[0, 4] == rgb[0, 0]).all()  # clipped to [0, far]
    with pytest.raises(ValueError, match="far must be a positive distance"):
        depth_rgb(np.zeros((2, 2)), far=0.0)


def test_depth_bar_image_runs_from_near_at_the_top_to_far():
    bar = depth_bar_image(144, far=10.0)
    assert bar.shape == (144, 44, 3) and bar.dtype == np.uint8
    top, bottom = bar[20, 4].astype(int), bar[136, 4].astype(int)
    assert top.sum() > 500 and bottom.sum() < 60
    with pytest.raises(ValueError, match="at least 40 x 30 pixels"):
        depth_bar_image(20, far=10.0)
    with pytest.raises(ValueError, match="ticks must be at least 2"):
        depth_bar_image(144, far=10.0, ticks=1)


def test_depth_figure_draws_a_row_per_obstacle_with_a_colour_bar(tmp_path):
    n = 6
    data = TensorDict(
        {
            keys.PIXELS: torch.randint(0, 255, (n, 3, 72, 178), dtype=torch.uint8),
            keys.DEPTH: torch.rand(n, 1, 72, 178),
            keys.NEXT_OBSTACLE: torch.tensor([1, 1, 2, 2, 0, 3]),
            keys.AHEAD: torch.tensor([2.0, 1.5, 2.5, 9.0, 0.0, 3.5]),
        },
        batch_size=[n],
    )
    path = depth_figure(ConvVAE(), data, tmp_path / "d.png")  # O3 is 3.5 m ahead: outside 1-3 m, no row
    with Image.open(path) as im:
        width, height = im.size
    assert width == 1200 and height == round(120 * (1.3 * 2 + 0.4))
    with pytest.raises(ValueError, match="no frame with an obstacle 1-3 m ahead"):
        depth_figure(ConvVAE(), data[4:5], tmp_path / "none.png")


@torch.no_grad()
def test_depth_error_with_a_depth_range_is_measured_against_the_clipped_depth(tmp_path):
    n = 3
    data = TensorDict(
        {
            keys.PIXELS: torch.randint(0, 255, (n, 3, 72, 178), dtype=torch.uint8),
            keys.DEPTH: torch.ones(n, 1, 72, 178),  # everything at the 10 m far plane
            keys.NEXT_OBSTACLE: torch.tensor([1, 1, 1]),
            keys.AHEAD: torch.tensor([2.0, 1.5, 2.5]),
        },
        batch_size=[n],
    )
    torch.manual_seed(0)
    vae = ConvVAE()
    pred = vae.decoder(vae.encode(data[keys.PIXELS]))
    ranged = depth_error_by_obstacle(vae, data, depth_range=4.0)[1]["depth_error_m"]
    plain = depth_error_by_obstacle(vae, data)[1]["depth_error_m"]
    assert ranged == pytest.approx(10 * (pred - 0.4).abs().mean().item(), rel=1e-5)
    assert plain == pytest.approx(10 * (pred - 1.0).abs().mean().item(), rel=1e-5)
    assert depth_figure(vae, data, tmp_path / "ranged.png", depth_range=4.0).exists()
