"""Adam (Kingma & Ba, 2015), step for step as ``torch.optim.Adam`` computes it on the CPU.

Why not ``torch.optim.Adam`` itself: its first use imports torch's compiler stack (dynamo,
sympy, mpmath: about 800 modules and 70 MiB in every agent process), which matters when a
machine runs tens of agent processes. This class does the same floating-point operations in
the same order as torch's single-tensor Adam (the CPU default; no weight decay, no amsgrad),
so it gives bit-identical parameters; a test checks that against torch's. It applies each
operation to all its tensors at once (``torch._foreach_*``, what torch's own multi-tensor Adam
uses: the same per-element arithmetic, one call instead of one per tensor), which is most of a
small network's step.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


class Adam:
    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        self.params = list(params)
        self.lr, (self.beta1, self.beta2), self.eps = lr, betas, eps
        self.step_count = 0
        self.exp_avg = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        self.step_count += 1
        step = float(self.step_count)
        bias_correction1 = 1 - self.beta1**step
        bias_correction2 = 1 - self.beta2**step
        step_size = self.lr / bias_correction1
        bias_correction2_sqrt = bias_correction2**0.5
        live = [k for k, p in enumerate(self.params) if p.grad is not None]
        if not live:
            return
        params, grads = [self.params[k] for k in live], [self.params[k].grad for k in live]
        m, v = [self.exp_avg[k] for k in live], [self.exp_avg_sq[k] for k in live]
        torch._foreach_lerp_(m, grads, 1 - self.beta1)
        torch._foreach_mul_(v, self.beta2)
        torch._foreach_addcmul_(v, grads, grads, value=1 - self.beta2)
        denom = torch._foreach_sqrt(v)
        torch._foreach_div_(denom, bias_correction2_sqrt)
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(params, m, denom, value=-step_size)

    def state_dict(self) -> dict:
        return {
            "step": self.step_count,
            "exp_avg": [m.clone() for m in self.exp_avg],
            "exp_avg_sq": [v.clone() for v in self.exp_avg_sq],
        }

    def load_state_dict(self, state: dict) -> None:
        self.step_count = int(state["step"])
        with torch.no_grad():
            for dst, src in zip(self.exp_avg + self.exp_avg_sq, state["exp_avg"] + state["exp_avg_sq"], strict=True):
                dst.copy_(src)
