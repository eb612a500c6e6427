"""Deterministic torch kernels for the duration of one call (encoding, training)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def deterministic(device: torch.device) -> Iterator[None]:
    """``torch.use_deterministic_algorithms`` and deterministic cuDNN while the block runs; the
    previous settings come back. On CUDA, cuBLAS is deterministic by contract only with
    ``CUBLAS_WORKSPACE_CONFIG=:4096:8`` (or ``:16:8``), without which torch would raise in every
    matmul: there the strict mode is used only when that variable is set (``benchmarks/
    v104e_device.sh`` sets it)."""
    enabled = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    cudnn = torch.backends.cudnn
    cudnn_flags = (cudnn.deterministic, cudnn.benchmark)
    strict = device.type != "cuda" or os.environ.get("CUBLAS_WORKSPACE_CONFIG") in {":4096:8", ":16:8"}
    try:
        if strict:
            torch.use_deterministic_algorithms(True)
        cudnn.deterministic, cudnn.benchmark = True, False
        yield
    finally:
        torch.use_deterministic_algorithms(enabled, warn_only=warn_only)
        cudnn.deterministic, cudnn.benchmark = cudnn_flags
