"""The package's one device resolver."""

from __future__ import annotations

from costmap_data.errors import ConfigError


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when CUDA is available, else ``cpu``; ``cpu``/``cuda``/``cuda:N`` pass through.

    Raises :class:`ConfigError` for ``cuda`` when no CUDA device is available and for anything else.
    """
    import torch

    device = str(device)
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return device
    if device == "cuda" or device.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device {device!r} requested but CUDA is not available", hint="use --device cpu")
        return device
    raise ConfigError(f"unknown device {device!r}", hint="use auto, cpu, cuda or cuda:N")
