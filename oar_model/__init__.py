"""OAR model: frame-stable object encoder, observer-aware relation pathways, losses (torch).

The names below are imported on first use (PEP 562), so that ``oar_model.config`` loads without torch: the
command line reads ModelConfig's defaults for `oar train --help`."""
from __future__ import annotations

import importlib

_HOMES = {"ModelConfig": "oar_model.config", "compute_loss": "oar_model.losses", "orth_loss": "oar_model.losses",
          "OARModel": "oar_model.oar", "build_model": "oar_model.oar", "check_batch": "oar_model.oar"}
__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module 'oar_model' has no attribute {name!r}")
    value = getattr(importlib.import_module(_HOMES[name]), name)
    globals()[name] = value  # found directly from now on
    return value
