"""Adam as Keras applies it: the reference's optimiser (docs/training.md).

Keras puts epsilon *outside* the bias correction::

    m_t = b1 m + (1 - b1) g            v_t = b2 v + (1 - b2) g^2
    w  -= lr * sqrt(1 - b2^t) / (1 - b1^t) * m_t / (sqrt(v_t) + eps)

``torch.optim.Adam`` divides by ``sqrt(v_t) / sqrt(1 - b2^t) + eps`` instead, so the same ``eps``
is ``1 / sqrt(1 - b2^t)`` times larger in the Keras form (31.6x at step 1, 1x after ~10k steps).
The difference is large where gradients are about ``eps`` in size (the deepest encoder layers of
M4Depth, ~1e-7 per element). Equivalently: torch Adam with ``eps_t = eps / sqrt(1 - b2^t)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import torch


class KerasAdam(torch.optim.Optimizer):
    """Keras' Adam (no weight decay, no amsgrad, no clipping), with torch's per-parameter state.

    Args:
        params: parameters or parameter groups.
        lr: learning rate (the reference: 1e-4).
        betas: (beta_1, beta_2), Keras' defaults (0.9, 0.999).
        eps: Keras' epsilon (1e-7), added to ``sqrt(v_t)`` after the bias correction of ``lr``.

    The state of each parameter is ``step`` (a float32 scalar tensor, as torch's Adam keeps it),
    ``exp_avg`` and ``exp_avg_sq``; it is saved and restored with the optimiser's state dict.
    """

    def __init__(
        self, params: Iterable[Any], lr: float = 1e-4, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-7
    ) -> None:
        if not lr > 0.0:
            raise ValueError(f"KerasAdam: lr must be > 0, got {lr}")
        if not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"KerasAdam: betas must lie in [0, 1), got {tuple(betas)}")
        if not eps >= 0.0:
            raise ValueError(f"KerasAdam: eps must be >= 0, got {eps}")
        super().__init__(params, {"lr": lr, "betas": tuple(betas), "eps": eps})

    @torch.no_grad()
    def step(self, closure: Any = None) -> Any:  # noqa: D102 - torch.optim.Optimizer.step
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            # One update per (device, dtype, step count) bucket with torch's _foreach_ kernels: a
            # per-parameter loop issues ~7 small operators per tensor (~1,000 per step for M4Depth),
            # which dominates on a CPU; the per-element arithmetic is the same.
            buckets: dict[tuple, list[torch.Tensor]] = {}
            for param in group["params"]:
                if param.grad is None:
                    continue
                if param.grad.is_sparse:
                    raise RuntimeError("KerasAdam does not support sparse gradients")
                state = self.state[param]
                if not state:
                    state["step"] = torch.zeros((), dtype=torch.float32)
                    state["exp_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                state["step"] += 1
                buckets.setdefault((param.device, param.dtype, float(state["step"])), []).append(param)
            for (_, _, t), params in buckets.items():
                self._update(params, group, t)
        return loss

    def _update(self, params: list[torch.Tensor], group: dict, t: float) -> None:
        beta1, beta2 = group["betas"]
        grads = [p.grad for p in params]
        exp_avgs = [self.state[p]["exp_avg"] for p in params]
        exp_avg_sqs = [self.state[p]["exp_avg_sq"] for p in params]
        torch._foreach_lerp_(exp_avgs, grads, 1.0 - beta1)
        torch._foreach_mul_(exp_avg_sqs, beta2)
        torch._foreach_addcmul_(exp_avg_sqs, grads, grads, value=1.0 - beta2)
        step_size = group["lr"] * math.sqrt(1.0 - beta2**t) / (1.0 - beta1**t)
        denominators = torch._foreach_sqrt(exp_avg_sqs)
        torch._foreach_add_(denominators, group["eps"])
        torch._foreach_addcdiv_(params, exp_avgs, denominators, value=-step_size)
