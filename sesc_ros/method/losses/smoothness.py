"""Edge-aware smoothness ``|d disp| exp(-|d I|)`` on mean-normalised disparity."""

from __future__ import annotations

from torch import Tensor


def smoothness_loss(depth: Tensor, image: Tensor) -> Tensor:
    disp = 1.0 / depth
    disp = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    dx = (disp[..., :, :-1] - disp[..., :, 1:]).abs()
    dy = (disp[..., :-1, :] - disp[..., 1:, :]).abs()
    ix = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    iy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (dx * (-ix).exp()).mean() + (dy * (-iy).exp()).mean()
