"""OARModel: config, shapes, frame-stable object logits, losses, graph ops, overfitting, every switch combination."""
from __future__ import annotations

import itertools

import pytest
import torch

from oar_model import ModelConfig, build_model, check_batch, compute_loss, orth_loss
from tests.oar_model.conftest import SMALL

pytestmark = pytest.mark.usefixtures("single_thread")


def _model(seed: int = 0, **overrides):
    torch.manual_seed(seed)
    cfg = ModelConfig(**{**SMALL, **overrides})
    return build_model(cfg), cfg


def test_config_round_trip_and_unknown_keys_fail():
    cfg = ModelConfig(encoder="pointnet", dep_columns=(1, 2, 3, 4))
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.ind_columns == (0, *range(5, 26))
    with pytest.raises(ValueError, match="ckpt.pt.*hiden"):
        ModelConfig.from_dict({"hiden": 256}, source="ckpt.pt")
    with pytest.raises(ValueError, match="encoder"):
        ModelConfig(encoder="rimae")
    with pytest.raises(ValueError, match="dep_columns"):
        ModelConfig(dep_columns=(1, 26))


def test_output_shapes_specialised(make_batch):
    model, cfg = _model()
    batch = make_batch(n_graphs=2, n_objects=4)
    out = model.eval()(batch)
    assert out["obj_logits"].shape == (8, 160)
    assert out["rel_logits"].shape == (24, 26)
    assert out["z_ind"].shape == out["z_dep"].shape == (24, 32)
    assert out["aux_ind"].shape == (24, 22) and out["aux_dep"].shape == (24, 4)


def test_unspecialised_has_no_pathway_outputs(make_batch):
    model, _ = _model(specialize=False)
    out = model.eval()(make_batch())
    assert set(out) == {"obj_logits", "rel_logits"}


def test_malformed_batch_names_key_and_expected_shape(make_batch):
    batch = make_batch()
    batch["d_dep"] = batch["d_dep"][:, :5]
    with pytest.raises(ValueError, match=r"d_dep.*\(24, 5\).*\(24, 7\)"):
        check_batch(batch, 32, {"d_dep": 7})
    with pytest.raises(ValueError, match=r"points.*\(K, 128, 3\)"):
        check_batch(make_batch(), 128, {})


@pytest.mark.parametrize("degrees", [90, 180, 270])
def test_object_logits_identical_across_cardinal_frames(make_batch, rotate_yaw, degrees):
    model, _ = _model()
    model.eval()
    batch = make_batch(n_graphs=2, n_objects=4, seed=5)
    rotated = dict(batch, points=rotate_yaw(batch["points"], degrees),
                   d_dep=torch.randn_like(batch["d_dep"]), d_uni=torch.randn_like(batch["d_uni"]))
    with torch.no_grad():
        before, after = model(batch), model(rotated)
    assert (before["obj_logits"] - after["obj_logits"]).abs().max().item() <= 1e-5
    # Negative control: the relation logits do read the observer-dependent descriptor.
    assert (before["rel_logits"] - after["rel_logits"]).abs().max().item() > 1e-4


def test_object_logits_depend_on_frame_without_oage(make_batch):
    # Without OAGE the node GNN reads d_uni (frame-dependent), so object logits follow it.
    model, _ = _model(oage=False)
    batch = make_batch()
    with torch.no_grad():
        a = model.eval()(batch)["obj_logits"]
        b = model(dict(batch, d_uni=torch.randn_like(batch["d_uni"])))["obj_logits"]
    assert (a - b).abs().max().item() > 1e-4


def test_orth_loss_is_mean_absolute_cosine():
    z_ind = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    z_dep = torch.tensor([[0.0, 2.0], [-3.0, -3.0]])
    assert orth_loss(z_ind, z_dep).item() == pytest.approx(0.5)


def test_compute_loss_combines_parts_with_weights(make_batch):
    model, cfg = _model(lambda_obj=2.0, lambda_rel=0.5, lambda_orth=0.3, lambda_aux=0.7, beta=1.5)
    batch = make_batch()
    out = model.eval()(batch)
    loss, parts = compute_loss(out, batch, cfg)
    assert set(parts) == {"obj", "bce", "orth", "aux"} and all(isinstance(v, float) for v in parts.values())
    expected = 2.0 * parts["obj"] + 0.5 * (parts["bce"] + 0.3 * parts["orth"] + 0.7 * parts["aux"])
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    labels = batch["rel_labels"]
    dep = torch.nn.functional.binary_cross_entropy_with_logits(out["aux_dep"], labels[:, 1:5])
    ind = torch.nn.functional.binary_cross_entropy_with_logits(out["aux_ind"], labels[:, [0, *range(5, 26)]])
    assert parts["aux"] == pytest.approx((ind + 1.5 * dep).item(), rel=1e-5)


def test_summed_bce_sums_each_edge_over_its_predicates(make_batch):
    model, cfg = _model(bce_reduction="sum", beta=1.5)
    batch = make_batch()
    out = model.eval()(batch)
    _, parts = compute_loss(out, batch, cfg)
    labels = batch["rel_labels"].float()
    per_entry = torch.nn.functional.binary_cross_entropy_with_logits(out["rel_logits"], labels, reduction="none")
    assert parts["bce"] == pytest.approx(per_entry.sum(dim=1).mean().item(), rel=1e-5)
    dep = torch.nn.functional.binary_cross_entropy_with_logits(out["aux_dep"], labels[:, 1:5], reduction="none")
    ind = torch.nn.functional.binary_cross_entropy_with_logits(out["aux_ind"], labels[:, [0, *range(5, 26)]],
                                                               reduction="none")
    assert parts["aux"] == pytest.approx((ind.sum(1).mean() + 1.5 * dep.sum(1).mean()).item(), rel=1e-5)
    _, mean_parts = compute_loss(out, batch, ModelConfig(**{**SMALL, "beta": 1.5}))
    assert parts["bce"] == pytest.approx(26 * mean_parts["bce"], rel=1e-5)
    assert parts["orth"] == pytest.approx(mean_parts["orth"], rel=1e-6), "L_orth does not change"
    with pytest.raises(ValueError, match="bce_reduction"):
        ModelConfig(bce_reduction="total")


def test_loss_falls_when_overfitting_two_subgraphs(make_batch):
    model, cfg = _model(dropout=0.0, n_points=16, fsoe_patches=4, fsoe_k=4, fsoe_layers=1)
    batch = make_batch(n_graphs=2, n_objects=4, n_points=16, seed=7)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(100):
        loss, _ = compute_loss(model.train()(batch), batch, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]


SWITCHES = list(itertools.product(["fsoe", "pointnet"], [True, False], [True, False]))


@pytest.mark.parametrize("encoder,specialize,oage", SWITCHES)
def test_every_switch_combination_trains_one_step(make_batch, encoder, specialize, oage):
    model, cfg = _model(encoder=encoder, specialize=specialize, oage=oage)
    batch = make_batch()
    before = [p.detach().clone() for p in model.parameters()]
    loss, parts = compute_loss(model.train()(batch), batch, cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    opt.zero_grad()
    loss.backward()
    opt.step()
    assert torch.isfinite(loss)
    assert (parts["orth"] > 0) == specialize
    no_grad = [n for n, p in model.named_parameters() if p.grad is None]
    assert not no_grad, f"parameters without gradient: {no_grad}"
    assert all(not torch.equal(a, p) for a, p in zip(before, model.parameters()))


@pytest.mark.parametrize("encoder, specialize, oage, shared", [
    ("fsoe", True, True, ("nodes", "z_ind")), ("fsoe", False, True, ("nodes",)), ("fsoe", True, False, ()),
    ("fsoe", False, False, ()), ("pointnet", True, True, ()), ("pointnet", False, False, ())])
def test_forward_frames_equals_one_forward_per_frame(make_batch, rotate_yaw, encoder, specialize, oage, shared):
    model, _ = _model(encoder=encoder, specialize=specialize, oage=oage)
    model.eval()
    assert model.frame_invariant == shared
    batch = make_batch(n_graphs=2, n_objects=4, seed=3)
    frames = [batch] + [dict(batch, points=rotate_yaw(batch["points"], t), d_dep=torch.randn_like(batch["d_dep"]),
                             d_uni=torch.randn_like(batch["d_uni"])) for t in (90, 180, 270)]
    with torch.no_grad():
        each, together = [model(b) for b in frames], model.forward_frames(frames)
    for a, b in zip(each, together):
        assert set(a) == set(b)
        assert (a["rel_logits"].sigmoid() - b["rel_logits"].sigmoid()).abs().max().item() <= 1e-6
        assert (a["obj_logits"].softmax(-1) - b["obj_logits"].softmax(-1)).abs().max().item() <= 1e-6
    if shared:  # what is shared is computed once: the same tensor object in every frame
        assert all(t["obj_logits"] is together[0]["obj_logits"] for t in together)


@pytest.mark.parametrize("n_frames", [1, 3])
def test_forward_frames_with_one_relation_gnn_and_a_single_frame(make_batch, n_frames):
    model, _ = _model(shared_relation_gnn=True)
    model.eval()
    batch = make_batch(n_graphs=2, n_objects=4, seed=4)
    frames = [batch] + [dict(batch, d_dep=torch.randn_like(batch["d_dep"])) for _ in range(n_frames - 1)]
    with torch.no_grad():
        each, together = [model(b) for b in frames], model.forward_frames(frames)
    assert len(together) == n_frames
    for a, b in zip(each, together):
        assert list(a) == list(b)
        for key in a:
            assert (a[key] - b[key]).abs().max().item() <= 1e-5, key


def test_shared_relation_gnn_uses_one_set_of_weights():
    shared, _ = _model(shared_relation_gnn=True)
    separate, _ = _model()
    assert shared.gnn_dep is shared.gnn_ind
    n = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert n(separate) - n(shared) == n(separate.gnn_dep)
    with pytest.raises(ValueError, match="shared_relation_gnn"):
        ModelConfig(specialize=False, shared_relation_gnn=True)


def test_config_from_vocabulary_takes_counts_and_directional_columns():
    from oar_data.types import Vocabulary

    vocab = Vocabulary(classes=("a", "b", "c"), relationships=("none", "x", "behind", "left", "front", "right"))
    cfg = ModelConfig.from_vocabulary(vocab, hidden=32, n_points=32, fsoe_patches=8, fsoe_k=8)
    assert (cfg.n_classes, cfg.n_predicates, cfg.dep_columns) == (3, 5, (2, 4, 3, 1))
    assert cfg.ind_columns == (0,)
    assert ModelConfig().dep_columns == (1, 2, 3, 4)  # the official relationships.txt


def test_every_registered_encoder_has_a_builder():
    from oar_data.registry import ENCODERS
    from oar_model.oar import ENCODER_BUILDERS

    assert tuple(ENCODER_BUILDERS) == ENCODERS
