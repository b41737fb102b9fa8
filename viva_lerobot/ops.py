"""Tensor operations shared by the value and the RL networks, written for speed on CPU.

A batched matmul with ONE output column, (K, B, in) @ (K, in, 1), is MKL's slow case: measured on an
AMD EPYC (AVX2, torch 2.11, 1 thread), `torch.bmm` takes 1.1 ms for (2, 768, 512) against 0.13 ms as
two `torch.mv` (0.93 against 0.20 ms for (10, 256, 256)), and its weight gradient 2.2 against 0.15 ms.
Every value head and critic ends in such a layer, so they run it as one `mv` per ensemble member.
(`benchmarks/icvf_throughput.py` and `benchmarks/rl_updates.py` time the whole steps; perf.GemmBench runs
these products the same way, so the roofline is not lowered by the slow case.)
"""

from __future__ import annotations

import torch


def batched_matvec(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """(K, B, n) @ (K, n, 1) -> (K, B, 1), one matrix-vector product per member (autograd-friendly)."""
    columns = weight.squeeze(-1).unbind(0)
    return torch.stack([torch.mv(rows, w) for rows, w in zip(x.unbind(0), columns)]).unsqueeze(-1)


def batched_matvec_t(x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """x^T @ v per member: (K, B, n), (K, B, 1) -> (K, n, 1) (the weight gradient of `batched_matvec`)."""
    return torch.stack([torch.mv(rows.t(), col) for rows, col in zip(x.unbind(0), v.squeeze(-1).unbind(0))]
                       ).unsqueeze(-1)
