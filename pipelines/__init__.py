"""One module per CLI stage, each with ``run(cfg)``."""
