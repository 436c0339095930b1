"""The stages of the `oar` command line, one module each with a frozen config and ``run(cfg)`` (``experiment/`` a
package; ``predict_batch`` is `oar predict`'s many-scan mode), and beside them the helpers they share, in
subpackages named by idea: ``training/``, ``graphs/``, ``inputs/``, ``reports/``, ``common/``
(docs/architecture.md)."""
