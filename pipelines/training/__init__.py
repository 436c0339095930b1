"""A training run and the files it leaves: what it is told (config: TrainConfig, model_config), the run folder and
its resume checks (run_folder), checkpoints (checkpoint), encoder.pt between `oar pretrain` and `oar train --init`
(encoder_init), and how a run trains: the learning-rate schedule (lr_schedule), the forward's precision
(precision) and the class-pair prior filled in before the first step (pair_prior)."""
