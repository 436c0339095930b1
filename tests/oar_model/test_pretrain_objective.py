"""Latent-prediction pretraining of FSOE: the encoder stays exactly yaw-invariant while its weights change, the
masked view is the full encoding restricted to its patches, and the teacher follows the EMA schedule."""
import pytest
import torch

from oar_model.fsoe import FSOEncoder
from oar_model.pretrain import EMA_END, EMA_START, LatentPretrainer, ema_momentum, visible_count

YAWS = (37.5, 90, 123.4, 180, 271.3)


def _max_yaw_change(encoder, points, rotate_yaw) -> float:
    encoder.eval()
    with torch.no_grad():
        base = encoder(points)
        return max((base - encoder(rotate_yaw(points, d))).abs().max().item() for d in YAWS)


def test_encoder_is_yaw_invariant_before_and_after_pretraining_steps(make_batch, rotate_yaw, single_thread):
    torch.manual_seed(0)
    points = make_batch(n_graphs=2, n_objects=6, n_points=64)["points"]
    pre = LatentPretrainer(FSOEncoder(32, n_patches=8, k=8, dim=32, heads=2), mask_ratio=0.75)
    before = {k: v.clone() for k, v in pre.encoder.state_dict().items()}
    assert _max_yaw_change(pre.encoder, points, rotate_yaw) <= 1e-5
    opt = torch.optim.AdamW(pre.trained_parameters(), lr=1e-2)
    losses = []
    for step in range(15):
        pre.train()
        loss = pre.loss(rotate_yaw(points, 24.0 * step))  # any frame: the objective sees invariants only
        opt.zero_grad()
        loss.backward()
        opt.step()
        pre.update_teacher(ema_momentum(step, 15))
        losses.append(float(loss.detach()))
    assert any(not torch.equal(before[k], v) for k, v in pre.encoder.state_dict().items())
    assert _max_yaw_change(pre.encoder, points, rotate_yaw) <= 1e-5
    assert all(torch.isfinite(torch.tensor(losses)))


def test_masked_view_with_every_patch_is_the_full_encoding(make_batch):
    torch.manual_seed(1)
    enc = FSOEncoder(32, n_patches=8, k=8, dim=32, heads=2).eval()
    inv = enc.invariants(make_batch(n_graphs=1, n_objects=3, n_points=64)["points"])
    keep = torch.stack([torch.randperm(8) for _ in range(3)])
    with torch.no_grad():
        full, masked = enc.encode_patches(inv), enc.encode_patches(inv, keep)
    rows = torch.arange(3)[:, None]
    assert (full[rows, keep] - masked).abs().max().item() <= 1e-5


def test_teacher_moves_by_the_momentum_and_only_trained_parameters_are_optimised():
    torch.manual_seed(2)
    pre = LatentPretrainer(FSOEncoder(16, n_patches=4, k=4, dim=16, heads=2), mask_ratio=0.5)
    trained = {id(p) for p in pre.trained_parameters()}
    assert all(id(p) not in trained for p in pre.teacher.parameters())
    assert not any(p.requires_grad for p in pre.teacher.parameters())
    with torch.no_grad():
        for p in pre.encoder.parameters():
            p.add_(1.0)
    t_before = [p.clone() for p in pre.teacher.parameters()]
    pre.update_teacher(0.9)
    for t0, t, s in zip(t_before, pre.teacher.parameters(), pre.encoder.parameters()):
        assert torch.allclose(t, 0.9 * t0 + 0.1 * s)


def test_momentum_rises_from_start_to_end():
    m = [ema_momentum(s, 50) for s in range(50)]
    assert m[0] == pytest.approx(EMA_START) and m[-1] == pytest.approx(EMA_END)
    assert all(a <= b for a, b in zip(m, m[1:]))


@pytest.mark.parametrize("ratio", [0.99, 0.01])
def test_a_mask_ratio_that_leaves_no_visible_or_no_masked_patch_is_refused(ratio):
    with pytest.raises(ValueError, match="mask_ratio"):
        visible_count(16, ratio)
    assert visible_count(16, 0.75) == 4
