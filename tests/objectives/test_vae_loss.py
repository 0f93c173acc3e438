import pytest
import torch
from tensordict import TensorDict

from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.objectives import VAELoss, gaussian_kl
from torchrl_vaenav.training import collect_frames


def batch(n=4):
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (n, 3, 72, 178), dtype=torch.uint8),
            "depth": torch.rand(n, 1, 72, 178),
        },
        batch_size=[n],
    )


def test_kl_of_the_prior_is_zero():
    zeros = torch.zeros(3, 32)
    assert torch.equal(gaussian_kl(zeros, zeros), torch.zeros(3))
    assert (gaussian_kl(torch.ones(3, 32), zeros) > 0).all()
    assert (gaussian_kl(zeros, torch.full((3, 32), 0.5)) > 0).all()


def test_outputs_and_gradients_reach_the_encoder():
    torch.manual_seed(0)
    vae = ConvVAE()
    out = VAELoss(vae, beta=0.5)(batch())
    assert set(out.keys()) == {"loss_reconstruction", "loss_kl", "loss", "depth_error_m"}
    assert torch.allclose(out["loss"], out["loss_reconstruction"] + 0.5 * out["loss_kl"])
    assert not out["depth_error_m"].requires_grad
    out["loss"].backward()
    first_conv = vae.encoder.convs[0].weight
    assert first_conv.grad is not None and first_conv.grad.abs().sum() > 0


def test_compute_is_forward_without_the_process_wide_modes():
    """`compute` returns what `forward` does (the same posterior draw from the same generator) and, unlike
    LossModule's wrapped `forward`, never sets the process's exploration type."""
    from torchrl.envs.utils import exploration_type

    vae, data = ConvVAE(), batch()
    seen = []
    hook = vae.register_forward_hook(lambda *_: seen.append(exploration_type()))
    forward = VAELoss(vae, generator=torch.Generator().manual_seed(3))(data)
    compute = VAELoss(vae, generator=torch.Generator().manual_seed(3)).compute(data)
    hook.remove()
    assert all(torch.equal(forward[k], compute[k]) for k in forward.keys())
    assert seen[0] is not None and seen[1] is None  # inside forward the loss's mode is set; inside compute not


def test_overfitting_a_small_batch():
    torch.manual_seed(0)
    data = collect_frames(40, seed=3, progress=False)[::10]  # 4 distinct frames along a flight
    vae = ConvVAE()
    loss = VAELoss(vae, beta=0.01)
    optim = torch.optim.Adam(vae.parameters(), lr=2e-3)
    first = loss(data)["loss_reconstruction"].item()
    for _ in range(100):
        value = loss(data)["loss"]
        optim.zero_grad()
        value.backward()
        optim.step()
    last = loss(data)["loss_reconstruction"].item()
    assert last < first / 20, (first, last)


def test_depth_range_reconstructs_the_depth_clipped_at_that_range():
    data = batch()
    data["depth"] = torch.linspace(0.0, 1.0, 72 * 178).reshape(1, 1, 72, 178).expand(4, 1, 72, 178).clone()
    clipped = data.clone()
    clipped["depth"] = clipped["depth"].clamp(max=0.4)  # 4 m of the 10 m far plane
    vae = ConvVAE()
    torch.manual_seed(1)
    ranged = VAELoss(vae, depth_range=4.0)(data)
    torch.manual_seed(1)
    plain_on_clipped = VAELoss(vae)(clipped)
    torch.manual_seed(1)
    plain = VAELoss(vae)(data)
    for key in ("loss_reconstruction", "depth_error_m"):
        assert torch.equal(ranged[key], plain_on_clipped[key]), key
    assert not torch.equal(ranged["loss_reconstruction"], plain["loss_reconstruction"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"beta": 0.0}, "beta"),
        ({"far": -1.0}, "far"),
        ({"depth_range": 0.0}, r"depth_range must be None or a range in \(0, far=10.0\] m, got 0.0"),
        ({"depth_range": 12.0}, r"depth_range must be None or a range in \(0, far=10.0\] m, got 12.0"),
        ({"depth_range": True}, "depth_range must be None or a range"),
    ],
)
def test_bad_hyperparameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VAELoss(ConvVAE(), **kwargs)


def test_mismatched_depth():
    data = batch()
    data["depth"] = torch.rand(4, 1, 36, 89)
    with pytest.raises(ValueError, match="depth has shape"):
        VAELoss(ConvVAE())(data)
