"""The authors' optimiser: tensorflow_addons' ``AdamW`` (on Keras's OptimizerV2 ``Adam``) as
their ``train.py`` builds it, step for step.

Per step k (t = k + 1), for every parameter with a gradient (biases and norms too)::

    w <- w - wd_k * w                                  decoupled decay, first; not times lr
    m <- m + (g - m) * (1 - b1)
    v <- v + (g^2 - v) * (1 - b2)
    w <- w - lr_k * sqrt(1 - b2^t) / (1 - b1^t) * m / (sqrt(v) + eps)

Keras adds eps to sqrt(v), not to the bias-corrected sqrt(v / (1 - b2^t)) as torch's
``AdamW`` does, which equals torch's form with eps scaled by sqrt(1 - b2^t): the two differ
at the first steps (up to 3.8 % at step 1) and for parameters with tiny second moments. The
gradient is the one computed before the decay. ``lr_k`` and ``wd_k`` come from the
schedule as float32 numbers, b1 and b2 are float32 (0.8999999761581421 and
0.9990000128746033 in float64 arithmetic), eps = 1e-8 (their ``train.py`` passes it; the
Keras default is 1e-7), and the scalar arithmetic runs in the parameter's dtype, as
Keras's hyper-variables are cast to it. The step count t is the optimiser's (Keras's
``iterations``), not a parameter's: a parameter without a gradient at a step is left
alone and later steps still use the global t.

The update runs with torch's multi-tensor (foreach) ops per device and dtype, the
operations in the order above (on this CPU 64 ms per step of the paper's 10.4 M
parameters against torch AdamW's 28 ms; a step's forward and backward take seconds).

Torch's ``AdamW`` cannot be configured to this: its eps would have to change every step
and it counts steps per parameter. It stays available as the recipe key
``optimizer: torch`` (``uplift.train.set_step_rates`` hands it ``wd / lr``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
import torch

#: Keras's float32 hyper-variables beta_1 and beta_2 and the epsilon of the authors' train.py
BETA_1 = float(np.float32(0.9))
BETA_2 = float(np.float32(0.999))
EPSILON = 1e-8


class KerasAdamW(torch.optim.Optimizer):
    """AdamW with Keras's update and tensorflow_addons' decoupled weight decay (see the
    module docstring). ``lr`` and ``weight_decay`` (the fraction of each weight removed
    per step) are per param group and set before each step (``set_rates``); each group
    also keeps ``step``, the number of steps done (t - 1 of the next step). State per
    parameter: ``exp_avg`` (m) and ``exp_avg_sq`` (v), as torch's Adam names them.

    Parameters
    ----------
    params : the parameters (or param groups) to optimise
    lr : float, learning rate per step
    weight_decay : float, decoupled weight decay per step (not multiplied by lr)
    betas : (b1, b2), rounded to float32 as Keras holds them
    eps : float, added to sqrt(v)
    """

    def __init__(self, params: Iterable, lr: float = 4e-5, weight_decay: float = 4e-6,
                 betas: tuple[float, float] = (BETA_1, BETA_2), eps: float = EPSILON) -> None:
        if lr <= 0 or weight_decay < 0 or eps <= 0:
            raise ValueError(f"need lr > 0, weight_decay >= 0, eps > 0; got {lr}, "
                             f"{weight_decay}, {eps}")
        betas = (float(np.float32(betas[0])), float(np.float32(betas[1])))
        super().__init__(params, dict(lr=lr, weight_decay=weight_decay, betas=betas,
                                      eps=eps, step=0))

    def set_rates(self, lr: float, weight_decay: float) -> None:
        """lr and weight decay of the next step in every group, rounded to float32 (the
        schedule's values as Keras hands them to the update)."""
        for group in self.param_groups:
            group["lr"] = float(np.float32(lr))
            group["weight_decay"] = float(np.float32(weight_decay))

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            group["step"] += 1
            batches: dict[tuple, list] = {}
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise RuntimeError("KerasAdamW does not take sparse gradients")
                state = self.state[p]
                if not state:
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p,
                                                           memory_format=torch.preserve_format)
                lists = batches.setdefault((p.device, p.dtype), ([], [], [], []))
                for dest, tensor in zip(lists, (p, p.grad, state["exp_avg"],
                                                state["exp_avg_sq"]), strict=True):
                    dest.append(tensor)
            for (_, dtype), (params, grads, ms, vs) in batches.items():
                _update(params, grads, ms, vs, *_scalars(group, dtype))
        return loss


def _scalars(group: dict, dtype: torch.dtype) -> tuple[float, float, float, float, float]:
    """(wd, 1 - b1, 1 - b2, alpha, eps) of the group's current step, computed in the
    parameters' floating dtype as Keras does (float16 / bfloat16 parameters: float32)."""
    ftype = np.float64 if dtype == torch.float64 else np.float32
    t = ftype(group["step"])
    b1, b2 = ftype(group["betas"][0]), ftype(group["betas"][1])
    one = ftype(1)
    alpha = ftype(group["lr"]) * np.sqrt(one - b2 ** t) / (one - b1 ** t)
    return (float(ftype(group["weight_decay"])), float(one - b1), float(one - b2),
            float(alpha), float(ftype(group["eps"])))


def _update(params: list[torch.Tensor], grads: list[torch.Tensor], ms: list[torch.Tensor],
            vs: list[torch.Tensor], wd: float, c1: float, c2: float, alpha: float,
            eps: float) -> None:
    """One step of parameters of one device and dtype, in place, with torch's multi-tensor
    (foreach) ops: decay, moments, Keras's Adam update (the module docstring's lines, in
    that order of operations)."""
    if wd:
        torch._foreach_sub_(params, torch._foreach_mul(params, wd))      # w -= wd w
    diff = torch._foreach_sub(grads, ms)
    torch._foreach_mul_(diff, c1)
    torch._foreach_add_(ms, diff)                                        # m += (g - m) c1
    square = torch._foreach_mul(grads, grads)
    torch._foreach_sub_(square, vs)
    torch._foreach_mul_(square, c2)
    torch._foreach_add_(vs, square)                                      # v += (g^2 - v) c2
    denom = torch._foreach_sqrt(vs)
    torch._foreach_add_(denom, eps)
    update = torch._foreach_mul(ms, alpha)
    torch._foreach_div_(update, denom)
    torch._foreach_sub_(params, update)                       # w -= m alpha / (sqrt(v) + eps)
