"""OAR model: frame-stable object encoder, observer-aware relation pathways, losses.

Names are imported lazily so that ``import oar_model.metrics`` (numpy only) does not pull in torch.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "ModelConfig": "oar_model.config",
    "OARModel": "oar_model.oar",
    "build_model": "oar_model.oar",
    "check_batch": "oar_model.oar",
    "compute_loss": "oar_model.losses",
    "orth_loss": "oar_model.losses",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'oar_model' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
