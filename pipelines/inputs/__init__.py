"""What a user hands a stage, read and checked before any work: one scan (scan_input) and a pose reduced to a frame
(observer) for `oar predict`, a predictions file for `oar evaluate --predictions` (predictions_input), and for
`oar preprocess` the dataset cut into a plan of shards (preprocess_plan) and the --out folder it may take over
(preprocess_folder)."""
