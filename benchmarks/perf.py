"""How close a training step runs to the machine's limit: its floating-point work, counted
analytically, against the machine's sustained matmul rate for the step's OWN matrix shapes.

- `Gemm` is one (batched) matrix product; `flops` = 2 * batch * m * k * n (a multiply and an add
  per term, as `torch.utils.flop_counter` counts). A step is the list of the products it does:
  `icvf_step_gemms` (the value trainer's `update_step`) and `rlpd_update_gemms` (one
  `SACRLPD.update`). Convolutions count as their im2col products (rows = images * output pixels,
  inner = in-channels * kernel area, columns = out-channels).
- Elementwise work (LayerNorm, activations, the loss, Adam, Polyak) is left out: a few percent of
  the FLOPs, bound by memory rather than arithmetic; so is the ensemble's bias (a broadcast add).
- Backward: every layer gets its weight gradient (when trained) and its input gradient when
  something before it needs one (a trained layer or an input that requires grad); the first
  layer of a network fed with data or with a detached feature gets none. Forward-only passes
  (targets, no-grad features) count once.
- `tests/test_perf.py` checks these counts against hand computations and against torch's own
  count (`FlopCounterMode`) of the real modules and of whole real steps.
- `GemmBench` runs exactly the step's list of products (same shapes, same dtype, same device and
  threads) with nothing else; `time_interleaved` times it and the step in alternating rounds, so a
  shared machine's load falls on both alike. `roofline_fraction` = (step FLOPs / step time) /
  (the same FLOPs / the products' time) = products' time / step time: 1.0 is a step that does
  nothing but its matmuls at the rate the matmul library reaches for those shapes. The bench's
  operands are contiguous, so a transposed operand in the real step (x^T in dW) or a broadcast
  input (one state for every ensemble member) may run a little faster or slower than here.

The benchmarks print the figures with `cpu_report()` (the CPU's name and the flags that decide the
speed), so a figure always carries the machine it came from.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from itertools import pairwise

import torch
from torch import nn

# The CPU flags that decide matmul speed (AVX2 / AVX-512 width, FMA, bf16 and AMX units).
SPEED_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "amx_fp16")


@dataclass(frozen=True)
class Gemm:
    """C (batch, m, n) = A (batch, m, k) @ B (batch, k, n)."""

    batch: int
    m: int
    k: int
    n: int
    what: str = ""

    @property
    def flops(self) -> int:
        return 2 * self.batch * self.m * self.k * self.n


def total_flops(gemms: Iterable[Gemm]) -> int:
    return sum(g.flops for g in gemms)


# --- layers -----------------------------------------------------------------------------------------


def linear(rows: int, d_in: int, d_out: int, members: int = 1, *, weight_grad: bool = False,
           input_grad: bool = False, what: str = "") -> list[Gemm]:
    """One (ensemble of) Linear layer(s) on `rows` inputs: forward, and the backward products asked for."""
    out = [Gemm(members, rows, d_in, d_out, f"{what} fwd")]
    if weight_grad:  # dW = x^T @ dy
        out.append(Gemm(members, d_in, rows, d_out, f"{what} dW"))
    if input_grad:  # dx = dy @ W^T
        out.append(Gemm(members, rows, d_out, d_in, f"{what} dx"))
    return out


def mlp(rows: int, dims: Sequence[int], members: int = 1, *, backward: bool = False, weight_grad: bool = True,
        first_input_grad: bool = False, what: str = "mlp") -> list[Gemm]:
    """An MLP with layer widths `dims` (input first, output last). With `backward`: every layer's input
    gradient but the first's (unless `first_input_grad`), and weight gradients when `weight_grad`."""
    out: list[Gemm] = []
    for i, (d_in, d_out) in enumerate(pairwise(dims)):
        out += linear(rows, d_in, d_out, members, weight_grad=backward and weight_grad,
                      input_grad=backward and (i > 0 or first_input_grad), what=f"{what}[{i}]")
    return out


def conv(images: int, c_in: int, c_out: int, kernel: tuple[int, int], out_hw: tuple[int, int], *,
         weight_grad: bool = False, input_grad: bool = False, what: str = "conv") -> list[Gemm]:
    """A 2-D convolution as its im2col product: (images * Ho * Wo, c_in * kh * kw) @ (c_in * kh * kw, c_out)."""
    rows, inner = images * out_hw[0] * out_hw[1], c_in * kernel[0] * kernel[1]
    return linear(rows, inner, c_out, weight_grad=weight_grad, input_grad=input_grad, what=what)


@dataclass(frozen=True)
class _Layer:
    """A Conv2d or Linear of an encoder, with its output size for one input."""

    module: nn.Module
    out_hw: tuple[int, int] | None  # None for a Linear


def _layers(encoder: nn.Module, example: torch.Tensor) -> list[_Layer]:
    """The encoder's Conv2d and Linear layers in the order one forward pass runs them (read with hooks
    on one example; the FLOPs then follow from the shapes alone)."""
    found: list[_Layer] = []

    def hook(module, _inputs, output):
        found.append(_Layer(module, tuple(output.shape[-2:]) if isinstance(module, nn.Conv2d) else None))

    handles = [m.register_forward_hook(hook) for m in encoder.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    try:
        with torch.no_grad():
            encoder(example)
    finally:
        for h in handles:
            h.remove()
    return found


def module_gemms(module: nn.Module, example: torch.Tensor, count: int, *, backward: bool,
                 first_input_grad: bool = False, what: str = "encoder") -> list[Gemm]:
    """The products of `module`'s Conv2d / Linear layers on `count` inputs shaped like `example` (one
    input with its batch dimension of 1). With `backward`: weight gradients, and input gradients of
    every layer but the first one run (unless `first_input_grad`)."""
    out: list[Gemm] = []
    for i, layer in enumerate(_layers(module, example)):
        m = layer.module
        dx = backward and (i > 0 or first_input_grad)
        if isinstance(m, nn.Conv2d):
            if m.groups != 1:
                raise NotImplementedError("grouped convolutions are not counted")
            out += conv(count, m.in_channels, m.out_channels, m.kernel_size, layer.out_hw, weight_grad=backward,
                        input_grad=dx, what=f"{what}.conv{i}")
        else:
            out += linear(count, m.in_features, m.out_features, weight_grad=backward, input_grad=dx,
                          what=f"{what}.linear{i}")
    return out


# --- the steps --------------------------------------------------------------------------------------


def icvf_encoder_gemms(model, count: int, *, backward: bool, what: str) -> list[Gemm]:
    """The value's encoder on `count` observations. The Fourier encoder's projection x @ B is a
    product with a fixed buffer (no Linear module), and its input is data, so it runs forward only."""
    from viva_lerobot.icvf.encoders import FourierEncoder

    encoder = model.encoder
    if isinstance(encoder, FourierEncoder):
        dims, features = encoder.freqs.shape
        return [Gemm(1, count, dims, features, f"{what}.fourier fwd")]
    return module_gemms(encoder, _example_input(model), count, backward=backward, what=what)


def icvf_heads_gemms(model, rows: int, *, backward: bool, input_grad: bool, what: str) -> list[Gemm]:
    """The value heads of an `ICVFValue` on `rows` (s, s+, z) triples (icvf/model.py: MonolithicHeads,
    MultilinearHeads). `input_grad`: the heads' inputs need a gradient (a trained encoder)."""
    cfg = model.config
    k, e, hidden = cfg.num_heads, model.encoder.out_dim, list(cfg.hidden_dims)
    if cfg.type == "monolithic":  # MLP_k(concat[e(s), e(s+), e(z)]) -> 1
        return mlp(rows, [3 * e, *hidden, 1], k, backward=backward, first_input_grad=input_grad, what=what)
    # multilinear: phi(s) on the states, psi on [s+; z] (one pass of 2 * rows), T(psi(z)), then A and B
    # on the d-wide products t * phi and t * psi (both need their input gradient: T, phi, psi are trained).
    d = hidden[-1]
    return (mlp(rows, [e, *hidden], k, backward=backward, first_input_grad=input_grad, what=f"{what}.phi")
            + mlp(2 * rows, [e, *hidden], k, backward=backward, first_input_grad=input_grad, what=f"{what}.psi")
            + mlp(rows, [d, *hidden], k, backward=backward, first_input_grad=True, what=f"{what}.T")
            + linear(rows, d, d, k, weight_grad=backward, input_grad=backward, what=f"{what}.A")
            + linear(rows, d, d, k, weight_grad=backward, input_grad=backward, what=f"{what}.B"))


def icvf_step_gemms(model, batch_size: int) -> list[Gemm]:
    """One value-trainer step (`icvf.trainer.update_step`, `icvf.loss.icvf_loss`) of `model` at `batch_size`:

    - target (no gradients, `ICVFValue.target_values`): the encoder on [s; s'; s+; z] (4B), the heads
      on the three evaluations V(s', s+, z), V(s', z, z), V(s, z, z) as one pass of 3B rows;
    - online (`ICVFValue.forward`): the encoder on [s; s+; z] (3B) and the heads on B rows, forward
      and backward (the heads' first layer passes its gradient back only when the encoder is trained)."""
    b = batch_size
    trained_encoder = any(p.requires_grad for p in model.encoder.parameters())
    return (icvf_encoder_gemms(model, 4 * b, backward=False, what="target.encoder")
            + icvf_heads_gemms(model, 3 * b, backward=False, input_grad=False, what="target.heads")
            + icvf_encoder_gemms(model, 3 * b, backward=trained_encoder, what="online.encoder")
            + icvf_heads_gemms(model, b, backward=True, input_grad=trained_encoder, what="online.heads"))


def _example_input(model) -> torch.Tensor:
    shape = list(model.config.obs_shape)
    if model.is_image:
        return torch.zeros(1, *shape, dtype=torch.uint8)
    return torch.zeros(1, *shape)


def rlpd_update_gemms(agent) -> list[Gemm]:
    """One `SACRLPD.update` (G = utd_ratio critic steps, one actor step, one temperature step):

    - next actions for all G slices in one actor pass (no gradients; pixels: the trunk and the
      actor's head on the G*B next observations first);
    - per critic step: the target critic's K sampled heads on B rows (pixels: the target trunk and
      head first), the E critics forward and backward (pixels: the trunk and critic head, trained,
      so the critics' first layer passes a gradient back);
    - the actor step: the actor forward and backward, the E critics forward and backward to the
      actions only (no weight gradients, `param_grads=False`; pixels: the trunk and critic head
      without gradients, the actor's head trained on the detached trunk features).
    The temperature step has no matmul."""
    cfg = agent.cfg
    b, g, e = cfg.batch_size, cfg.utd_ratio, cfg.num_critics
    k = cfg.critic_subset
    a = agent.action_dim
    hidden = list(cfg.hidden_dims)
    out: list[Gemm] = []
    pixel = agent.is_pixel
    if pixel:
        enc = agent.encoders
        example = torch.zeros(1, *agent.image_shape, dtype=torch.uint8)
        trunk_out, feat = enc.trunk.out_dim, cfg.pixels.latent_dim

        def trunk(rows, backward, what):
            return module_gemms(enc.trunk, example, rows, backward=backward, what=what)

        def head(rows, backward, input_grad, what):  # a LatentHead's Linear
            return linear(rows, trunk_out, feat, weight_grad=backward, input_grad=input_grad, what=what)
    else:
        feat = agent.obs_dim

    def actor(rows, backward, what):
        # For pixels the actor's input is its trained head's output, so its first layer passes a gradient back.
        return (mlp(rows, [feat, *hidden], backward=backward, first_input_grad=pixel, what=f"{what}.trunk")
                + linear(rows, hidden[-1], a, weight_grad=backward, input_grad=backward, what=f"{what}.mean")
                + linear(rows, hidden[-1], a, weight_grad=backward, input_grad=backward, what=f"{what}.log_std"))

    critic_dims = [feat + a, *hidden, 1]
    if pixel:
        out += trunk(g * b, False, "next.trunk") + head(g * b, False, False, "next.actor_head")
    out += actor(g * b, False, "next.actor")
    per_step: list[Gemm] = []
    if pixel:
        per_step += trunk(b, False, "target.trunk") + head(b, False, False, "target.head")
    per_step += mlp(b, critic_dims, k, what="target.critic")
    if pixel:
        per_step += trunk(b, True, "critic.trunk") + head(b, True, True, "critic.head")
    per_step += mlp(b, critic_dims, e, backward=True, first_input_grad=pixel, what="critic")
    out += per_step * g
    if pixel:
        out += trunk(b, False, "actor_step.trunk") + head(b, False, False, "actor_step.critic_head")
        out += head(b, True, False, "actor_step.actor_head")
    out += actor(b, True, "actor_step.actor")
    out += mlp(b, critic_dims, e, backward=True, weight_grad=False, first_input_grad=True, what="actor_step.critic")
    return out


# --- the machine's limit for those shapes -------------------------------------------------------------


class GemmBench:
    """Runs a step's products (exactly the list, in its dtype, on its device) and nothing else.

    The operands of every product are views of three shared buffers (the largest A, B and C of the
    list): the values do not change the time, and an image step's im2col products would otherwise
    hold gigabytes of distinct operands."""

    def __init__(self, gemms: Sequence[Gemm], dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
                 seed: int = 0):
        self.gemms, self.dtype, self.device = list(gemms), dtype, torch.device(device)
        if not self.gemms:
            raise ValueError("GemmBench: the step has no matrix products")
        gen = torch.Generator().manual_seed(seed)
        a_pool = torch.randn(max(g.batch * g.m * g.k for g in self.gemms), generator=gen).to(self.device, dtype)
        b_pool = torch.randn(max(g.batch * g.k * g.n for g in self.gemms), generator=gen).to(self.device, dtype)
        c_pool = torch.empty(max(g.batch * g.m * g.n for g in self.gemms), device=self.device, dtype=dtype)
        self._operands = []
        for g in self.gemms:
            a = a_pool[: g.batch * g.m * g.k].view(g.batch, g.m, g.k)
            b = b_pool[: g.batch * g.k * g.n].view(g.batch, g.k, g.n)
            c = c_pool[: g.batch * g.m * g.n].view(g.batch, g.m, g.n)
            self._operands.append((a, b, c) if g.batch > 1 else (a[0], b[0], c[0]))
        self.flops = total_flops(self.gemms)

    def __call__(self) -> None:
        for a, b, c in self._operands:
            if b.shape[-1] == 1:  # matrix-vector products: the fast way to run them (a batched matmul with
                # one output column is MKL's slow case, ~10x slower: viva_lerobot/ops.py)
                for ai, bi, ci in zip(a.view(-1, *a.shape[-2:]), b.view(-1, *b.shape[-2:]), c.view(-1, *c.shape[-2:])):
                    torch.mv(ai, bi[:, 0], out=ci[:, 0])
            elif a.shape[-1] == 1:  # an outer product (inner size 1): a broadcast multiply
                torch.mul(a, b, out=c)
            elif a.dim() == 3:
                torch.bmm(a, b, out=c)
            else:
                torch.mm(a, b, out=c)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_interleaved(fns: dict[str, Callable[[], object]], rounds: int = 5, seconds_per_round: float = 1.0,
                     device: str | torch.device = "cpu", warmup: int = 2) -> dict[str, float]:
    """Median seconds per call of each no-argument callable, timed in alternating rounds (each round
    calls each callable until `seconds_per_round` have passed, at least once)."""
    device = torch.device(device)
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    _sync(device)
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            n, start = 0, time.perf_counter()
            while True:
                fn()
                n += 1
                _sync(device)
                spent = time.perf_counter() - start
                if spent >= seconds_per_round:
                    break
            samples[name].append(spent / n)
    return {name: statistics.median(s) for name, s in samples.items()}


def roofline_figures(step_seconds: float, gemm_seconds: float, flops: int) -> dict:
    """The JSON figures of one step against its products' time (both measured in the same run)."""
    return {
        "step_gflop": round(flops / 1e9, 4),
        "achieved_gflops": round(flops / step_seconds / 1e9, 2),
        "roofline_gflops": round(flops / gemm_seconds / 1e9, 2),  # the matmul library's rate on the step's shapes
        "roofline_fraction": round(gemm_seconds / step_seconds, 3),
    }


def roofline_dtypes(device: str | torch.device) -> tuple[list[torch.dtype], str]:
    """The dtypes to measure the matmul rate in: float32 always, bf16 only where
    `viva_lerobot.precision.resolve("auto", device)` chooses it (elsewhere it is emulated and many
    times slower, which is no limit worth quoting); and the reason."""
    from viva_lerobot.precision import resolve

    auto = resolve("auto", device)
    return ([torch.float32, torch.bfloat16] if auto.is_bf16 else [torch.float32]), auto.reason


def measure_roofline(step: Callable[[], object], gemms: Sequence[Gemm], *, step_dtype: torch.dtype = torch.float32,
                     device: str | torch.device = "cpu", rounds: int = 5, seconds_per_round: float = 1.0,
                     warmup: int = 2) -> dict:
    """Time `step` against its products (in float32, and in bf16 where the hardware has it) in
    alternating rounds. `roofline_fraction` is against the products in `step_dtype`, the precision
    the step's matmuls run in. Returns the JSON figures, with the step's and every bench's seconds."""
    dtypes, reason = roofline_dtypes(device)
    if step_dtype not in dtypes:
        dtypes.append(step_dtype)
    benches = {f"gemms_{_dtype_name(d)}": GemmBench(gemms, d, device) for d in dtypes}
    times = time_interleaved({"step": step, **benches}, rounds, seconds_per_round, device, warmup)
    flops = total_flops(gemms)
    figures = roofline_figures(times["step"], times[f"gemms_{_dtype_name(step_dtype)}"], flops)
    figures["step_dtype"] = _dtype_name(step_dtype)
    for d in dtypes:
        figures[f"roofline_gflops_{_dtype_name(d)}"] = round(flops / times[f"gemms_{_dtype_name(d)}"] / 1e9, 2)
    if torch.bfloat16 not in dtypes:
        figures["bf16_roofline_skipped"] = reason
    figures["step_s"] = round(times["step"], 5)
    figures["num_gemms"] = len(gemms)
    return figures


def _dtype_name(dtype: torch.dtype) -> str:
    return {torch.float32: "float32", torch.bfloat16: "bf16", torch.float16: "fp16"}.get(dtype, str(dtype))


# --- the machine ------------------------------------------------------------------------------------


def cpu_report() -> dict:
    """The CPU's name, its speed-relevant flags, the cores this process may use, torch's threads and
    the load average (the machine may be shared: every figure carries it)."""
    from viva_lerobot.distributed import available_cores
    from viva_lerobot.precision import cpu_has_fast_bf16, cpu_info

    name, flags = cpu_info()
    fast_bf16, why = cpu_has_fast_bf16()
    report = {
        "cpu": name,
        "cpu_flags": [f for f in SPEED_FLAGS if f in flags],
        "torch_cpu_capability": _torch_capability(),
        "cores_available": available_cores(),
        "torch_threads": torch.get_num_threads(),
        "cpu_fast_bf16": fast_bf16,
        "cpu_bf16_reason": why,
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "torch": torch.__version__,
    }
    if torch.cuda.is_available():
        report["gpu"] = torch.cuda.get_device_name(0)
    return report


def _torch_capability() -> str:
    try:
        return torch.backends.cpu.get_cpu_capability()
    except AttributeError:
        return "unknown"
