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


def member_layer_norm_backward(grad: torch.Tensor, x: torch.Tensor, mean: torch.Tensor, rstd: torch.Tensor,
                               weight: torch.Tensor, bias: torch.Tensor
                               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The gradients (d x, d weight, d bias) of a LayerNorm over the last dim of (K, B, F) with a scale and
    offset per member ((K, 1, F) each), from the forward's row statistics: one ATen kernel per member
    writing into slices of one output. Against the ensemble-wide form (scale the gradient, two products
    and sums, a weightless backward): 3.4 against 5.8 ms for (10, 256, 256) on an AMD EPYC, 1 thread.
    (Per member in the forward too measured no faster, and ICVF's autograd LayerNorm with this backward
    gained 1-5% at one thread and lost 5% at two, so only the SAC-RLPD critics use it.)"""
    features = x.shape[-1]
    grad_x, grad_w, grad_b = torch.empty_like(x), torch.empty_like(weight), torch.empty_like(bias)
    for k in range(x.shape[0]):
        torch.ops.aten.native_layer_norm_backward.out(
            grad[k], x[k], [features], mean[k], rstd[k], weight[k, 0], bias[k, 0], [True, True, True],
            out0=grad_x[k], out1=grad_w[k, 0], out2=grad_b[k, 0])
    return grad_x, grad_w, grad_b
