"""Tiny torch detectors for the export tests (imported as tests.tools.tiny_net:CLASS).

TinyNet follows the contract: K = 5 slots from a pooled conv feature, boxes as centre +/- a
positive half-size in input pixels, sigmoid scores, argmax classes (int64), unit quaternions,
positive scales and a D = 8 shape code. The other classes each break one rule.
"""

from __future__ import annotations

import torch
from torch import nn

K, D, N_CLASSES = 5, 8, 3


class TinyNet(nn.Module):
    """A contract-conforming detector on any input size."""

    def __init__(self) -> None:
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(3, 8, 3, stride=2, padding=1), nn.ReLU(),
                                      nn.Conv2d(8, 16, 3, stride=2, padding=1), nn.ReLU())
        self.head = nn.Linear(16, K * (4 + 1 + N_CLASSES + 2 + 4 + 3 + D))

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        n, _, h, w = image.shape
        f = self.features(image).mean(dim=(2, 3))
        raw = self.head(f).view(n, K, -1)
        box, score, logits, ctr, rot, scale, code = raw.split(
            [4, 1, N_CLASSES, 2, 4, 3, D], dim=-1)
        size = torch.tensor([w, h], dtype=image.dtype)
        mid = torch.sigmoid(box[..., :2]) * size
        half = (torch.sigmoid(box[..., 2:]) * 0.4 + 0.05) * size
        return {
            "boxes": torch.cat([mid - half, mid + half], dim=-1),
            "scores": torch.sigmoid(score[..., 0]),
            "classes": logits.argmax(dim=-1),
            "centers": mid + torch.tanh(ctr) * half,
            "rotations": nn.functional.normalize(rot + torch.tensor([3.0, 0, 0, 0]), dim=-1),
            "scales": nn.functional.softplus(scale) + 0.1,
            "shape_codes": code,
        }


class ThreeDofRotations(TinyNet):
    """Breaks the contract: rotations have 3 values (axis-angle) instead of 4."""

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        out = super().forward(image)
        out["rotations"] = out["rotations"][..., 1:]
        return out


class FloatClasses(TinyNet):
    """Breaks the contract: classes are float scores."""

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        out = super().forward(image)
        out["classes"] = out["classes"].float()
        return out


class TupleOutput(TinyNet):
    """Breaks the contract: forward returns a tuple, not a dict."""

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(super().forward(image).values())


class NeedsArgs(nn.Module):
    """Cannot be built without arguments."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.width = width


class NoisyScores(TinyNet):
    """Passes the output checks but torch and onnxruntime disagree (fresh noise per call)."""

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        out = super().forward(image)
        out["scores"] = (out["scores"] + 0.1 * torch.rand_like(out["scores"])).clamp(0, 1)
        return out


class FixedBatch(TinyNet):
    """Bakes the trace's batch size 2 into the graph (a fixed batch dimension)."""

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        out = super().forward(image)
        out["scales"] = out["scales"].reshape(2, K, 3)
        return out
