"""The directional regulariser of VLAJS: agree with the teacher's direction, not its magnitude."""

from __future__ import annotations

from typing import Any


def directional_loss(
    mean: Any, target: Any, mask: Any, gripper_dim: int | None = -1, eps: float = 1e-8
) -> Any:
    """Mean of ``1 - cos(mean_action, teacher_target)`` over the masked steps.

    0 when aligned, 2 when opposed; the gripper dimension (``None``: no gripper) is left out;
    steps outside the teacher's windows (``mask`` false) and all-zero targets do not count.
    Returns a zero that still carries a gradient when no step counts."""
    import torch

    d = mean.shape[-1]
    keep = [i for i in range(d) if gripper_dim is None or i != gripper_dim % d]
    m = mean[..., keep]
    t = target[..., keep]
    valid = mask.bool() & (t.norm(dim=-1) > eps)
    if not bool(valid.any()):
        return (m * 0.0).sum()
    cos = torch.nn.functional.cosine_similarity(m[valid], t[valid], dim=-1, eps=eps)
    return (1.0 - cos).mean()
