"""Which device a command runs the model on: ``--device auto|cpu|cuda`` (auto: CUDA when torch sees a GPU)."""
from __future__ import annotations

from oar_data.registry import DEVICES


def resolve_device(name: str = "auto"):
    """The torch.device for ``name``; ``cuda`` without a usable GPU is a clear error, not a crash later."""
    import torch

    if name not in DEVICES:
        raise ValueError(f"device: got {name!r}, expected one of {DEVICES}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: torch sees no CUDA GPU here; expected --device cpu or auto")
    return torch.device(name)
