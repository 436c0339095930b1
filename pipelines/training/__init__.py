"""A training run and the files it leaves: the run folder and its resume checks (run_folder), checkpoints
(checkpoint), encoder.pt between `oar pretrain` and `oar train --init` (encoder_init), and how a run trains: the
learning-rate schedule (lr_schedule) and the forward's precision (precision)."""
