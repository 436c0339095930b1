"""ModelConfig.pair_prior: the class-pair prior a model combines its predictions with, filled in from the
sub-graphs it trains on (`oar train`, and bench/tools/attach_pair_prior.py for a run trained without it)."""
from __future__ import annotations


def fill_pair_prior(model, train_set, model_cfg) -> None:
    """ModelConfig.pair_prior: the class-pair prior of the sub-graphs the model trains on (``train_set``, their
    reference-frame labels) into the model's table, on the observer-independent columns."""
    import torch

    from oar_eval.pair_prior import fit, log_odds, shard_arrays

    prior = fit(shard_arrays(train_set), model_cfg.n_classes, model_cfg.n_predicates)
    model.pair_log_odds.copy_(torch.from_numpy(log_odds(prior, model_cfg.ind_columns)))
