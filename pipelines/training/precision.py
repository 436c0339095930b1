"""How `oar train` runs the model's forward: ``fp32``, ``bf16`` (a bfloat16 autocast), or ``auto`` (the default),
which is bf16 on a CPU with bf16 arithmetic in hardware and fp32 everywhere else.

bf16 wraps the training forward in ``torch.autocast(device, torch.bfloat16)``: matmuls and Linear layers take
bf16 inputs (fp32 accumulation) and give bf16 outputs, so the ops after them run in bf16 too; the weights, the
optimizer and the loss stay fp32 (the outputs are cast back before the loss). Only where bf16 is fast: a CPU
with AVX512-BF16 or AMX (oneDNN), or a CUDA GPU that supports it. Validation, evaluate, export-graphs and
predict always run in fp32. `python bench/step.py precision` measures the step against fp32, and
`python bench/time_to_accuracy.py` whole trainings: on such a CPU bf16 reaches fp32's quality within the seed
spread in less time, hence auto. auto is a CPU choice only: GPUs keep fp32 unless told (not measured there).
A run records the precision it resolved to, never "auto", so its identity says what it computed.
"""
from __future__ import annotations

from contextlib import nullcontext

from oar_data.registry import AUTO_PRECISION, PRECISIONS


def fast_bf16(device) -> bool:
    """Whether ``device`` (a torch.device) has bf16 arithmetic in hardware: a CPU with AVX512-BF16 or AMX, or a CUDA
    GPU with native bf16 (compute capability 8.0 on). Elsewhere torch emulates bf16, slower than fp32."""
    import torch

    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported(including_emulation=False))
    if device.type != "cpu":
        return False
    checks = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    return any(bool(check()) for check in checks if check is not None)


def check_precision(name: str, device) -> None:
    """Refuse a precision that is unknown, or bf16 where it would be emulated (slower than fp32, not faster)."""
    if name not in PRECISIONS:
        raise ValueError(f"precision: got {name!r}, expected one of {PRECISIONS}")
    if name == "bf16" and not fast_bf16(device):
        raise ValueError(f"--precision bf16: {device} has no bf16 arithmetic in hardware (a CPU needs AVX512-BF16 or "
                         "AMX, a GPU compute capability 8.0 or more); expected --precision fp32 (a bf16 run or work "
                         "folder continues only where bf16 is fast)")


def resolve_precision(name: str, device, resumed: str | None = None) -> str:
    """The precision ``name`` means on ``device``: itself, or for auto the resumed run's (``resumed``: its recorded
    precision, so that a run continues as it began) or bf16 on a CPU where it is fast, else fp32."""
    if name != AUTO_PRECISION:
        return name
    if resumed is not None:
        return resumed
    return "bf16" if device.type == "cpu" and fast_bf16(device) else "fp32"


def forward_context(name: str, device):
    """The context the training forward runs in: nothing for fp32, bfloat16 autocast for bf16."""
    import torch

    return torch.autocast(device.type, dtype=torch.bfloat16) if name == "bf16" else nullcontext()


def as_float(outputs: dict) -> dict:
    """The model's outputs with every floating tensor in float32 (what the losses are computed in)."""
    return {k: v.float() if v.is_floating_point() else v for k, v in outputs.items()}
