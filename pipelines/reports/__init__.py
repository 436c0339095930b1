"""Results as people read them: the paper's Tables 1-4 as data (paper_tables) and what `oar evaluate` shows and
writes, tables, CSV and PNGs (evaluate_report)."""
