"""Predicted scene graphs: a model run over shard items in one or more frames (predict_shards), the exported-graph
format of `oar export-graphs` and `oar predict` (graph_format), and their top-down pictures (graph_pictures)."""
