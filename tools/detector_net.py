"""The project's default detector: a small CenterNet-style network (torch, training / export).

A light conv backbone (stride 32) with an FPN-like top-down path to one stride-8 feature map
and one head of :data:`N_OUT` channels:

=========  ======  ==========================================================================
channels   name    meaning (at a peak cell, stride units unless said)
=========  ======  ==========================================================================
C          heat    class heatmaps (logits) peaking at the projected 3D box centre
4          ltrb    log distances from the cell centre to the box's left, top, right, bottom
2          offset  projected 3D box centre minus the cell centre
3          up      the CAD +y axis in the camera frame (normalised when decoded)
B          bins    yaw-bin logits: the CAD +x axis about ``up``, relative to the viewing ray
B          resid   position of the yaw inside each bin, in bin units (-0.5..0.5)
3          logs    log scale minus the class's mean log scale
D          code    shape code (compared with ``cad_models[].code``)
=========  ======  ==========================================================================

The yaw is allocentric: measured from the horizontal direction (perpendicular to ``up``) of
the ray through the object's centre, the ray computed with the nominal focal length
:data:`FOCAL` x input width (ScanNet and the VGA preset both have fx / width = 0.90).
Symmetric objects are trained with every symmetric copy's bin as a target, so a rot2 / rot4
/ inf object never has a "wrong" flip. ``forward`` decodes the top-K peaks in the graph
(3x3 max-pool NMS) and returns the ONNX contract dict (docs/onnx_contract.md).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vid2cad_fg.core.classes import CODE_DIM

CLASSES = ("bathtub", "bookshelf", "cabinet", "chair", "display", "sofa", "table", "trashbin",
           "bed", "lamp", "plant", "nightstand")
INPUT_HW = (120, 160)
STRIDE = 8
BINS = 16
TOP_K = 32
FOCAL = 0.9025                 # nominal fx / image width
MIN_SCORE = 0.02               # peaks below this are returned as empty slots (score 0)
N_OUT = len(CLASSES) + 4 + 2 + 3 + 2 * BINS + 3 + CODE_DIM
SPLITS = (len(CLASSES), 4, 2, 3, BINS, BINS, 3, CODE_DIM)
HEAD_NAMES = ("heat", "ltrb", "offset", "up", "bins", "resid", "logs", "code")


def conv_bn(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv + batch norm + ReLU."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class Backbone(nn.Module):
    """Five stride-2 stages; returns the stride 8, 16 and 32 features."""

    def __init__(self, widths: tuple[int, ...] = (16, 32, 64, 96, 128)) -> None:
        super().__init__()
        w = widths
        self.stem = nn.Sequential(conv_bn(5, w[0], 2))
        self.s4 = nn.Sequential(conv_bn(w[0], w[1], 2))
        self.s8 = nn.Sequential(conv_bn(w[1], w[2], 2), conv_bn(w[2], w[2]))
        self.s16 = nn.Sequential(conv_bn(w[2], w[3], 2), conv_bn(w[3], w[3]))
        self.s32 = nn.Sequential(conv_bn(w[3], w[4], 2), conv_bn(w[4], w[4]))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        c8 = self.s8(self.s4(self.stem(x)))
        c16 = self.s16(c8)
        return [c8, c16, self.s32(c16)]


class TopDown(nn.Module):
    """FPN-like path: upsample the coarse features and add the lateral ones, to stride 8."""

    def __init__(self, widths: tuple[int, ...] = (64, 96, 128), out: int = 64) -> None:
        super().__init__()
        self.lat = nn.ModuleList([nn.Conv2d(c, out, 1) for c in widths])
        self.smooth = nn.ModuleList([conv_bn(out, out) for _ in widths[:-1]])

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        x = self.lat[-1](feats[-1])
        for i in range(len(feats) - 2, -1, -1):
            lateral = self.lat[i](feats[i])
            up = F.interpolate(x, size=lateral.shape[-2:], mode="nearest")
            x = self.smooth[i](lateral + up)
        return x


class DefaultDetector(nn.Module):
    """The default detector; ``forward(image)`` returns the contract dict (see the module).

    Buffers (saved in the checkpoint): ``log_scale_mean`` (C, 3), the mean log scale of each
    class, and ``mean`` / ``std`` of the input normalisation (informational).
    """

    def __init__(self) -> None:
        super().__init__()
        self.backbone = Backbone()
        self.neck = TopDown()
        self.head = nn.Sequential(conv_bn(64, 64), nn.Conv2d(64, N_OUT, 1))
        self.register_buffer("log_scale_mean", torch.zeros(len(CLASSES), 3))
        nn.init.constant_(self.head[-1].bias[:len(CLASSES)], -4.0)

    def raw(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """Head maps at stride 8: name -> (N, c, h, w) (see the module's table)."""
        n, _, h, w = image.shape
        ys = torch.linspace(-1.0, 1.0, h, dtype=image.dtype).view(1, 1, h, 1).expand(n, 1, h, w)
        xs = torch.linspace(-1.0, 1.0, w, dtype=image.dtype).view(1, 1, 1, w).expand(n, 1, h, w)
        x = torch.cat([image, xs, ys], dim=1)
        out = self.head(self.neck(self.backbone(x)))
        return dict(zip(HEAD_NAMES, torch.split(out, SPLITS, dim=1)))

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """Decode the top-K peaks: the contract outputs in input pixels."""
        maps = self.raw(image)
        return decode(maps, self.log_scale_mean, image.shape[-1])


def peaks(heat: torch.Tensor, k: int) -> tuple[torch.Tensor, ...]:
    """Top-k local maxima of (N, C, h, w) heatmap logits: (N, k) scores, classes, cell x, y
    and flat cell index (``C h w`` must be at most 4096)."""
    n, c, h, w = heat.shape
    prob = torch.sigmoid(heat)
    keep = (F.max_pool2d(prob, 3, 1, 1) == prob).to(prob.dtype)
    flat = (prob * keep).reshape(n, c * h * w)
    # rank by the score quantised to 1/4095, ties by cell index: an order that float
    # rounding differences between runtimes (torch, onnxruntime) cannot shuffle
    rank = torch.arange(c * h * w, dtype=flat.dtype)
    key = torch.floor(flat * 4095.0) * 4096.0 + (4095.0 - rank)
    idx = torch.topk(key, k)[1]
    scores = torch.gather(flat, 1, idx)
    cls = torch.div(idx, h * w, rounding_mode="floor")
    cell = idx - cls * (h * w)
    ys = torch.div(cell, w, rounding_mode="floor")
    xs = cell - ys * w
    return scores, cls, xs, ys, cell


def gather(m: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
    """(N, c, h, w) map at (N, k) flat cells -> (N, k, c)."""
    n, c = m.shape[:2]
    flat = m.reshape(n, c, -1)
    return torch.gather(flat, 2, cell.unsqueeze(1).expand(n, c, cell.shape[1])).transpose(1, 2)


def yaw_frame(up: torch.Tensor, centre: torch.Tensor, width: int,
              height: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Unit ``u`` (..., 3) and the yaw reference axes ``a``, ``b`` perpendicular to it: ``a``
    the direction of the viewing ray through ``centre`` (..., 2 input pixels) with the
    component along ``u`` removed, ``b = u x a``."""
    u = F.normalize(up, dim=-1, eps=1e-6)
    f = FOCAL * width
    ray = torch.stack([(centre[..., 0] - width / 2) / f, (centre[..., 1] - height / 2) / f,
                       torch.ones_like(centre[..., 0])], dim=-1)
    a = F.normalize(ray - (ray * u).sum(-1, keepdim=True) * u, dim=-1, eps=1e-6)
    return u, a, torch.cross(u, a, dim=-1)


def rotation_from_yaw(u: torch.Tensor, a: torch.Tensor, b: torch.Tensor,
                      yaw: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) CAD -> camera rotation with CAD +y = ``u`` and CAD +x at ``yaw`` from
    ``a`` towards ``b``."""
    x = torch.cos(yaw).unsqueeze(-1) * a + torch.sin(yaw).unsqueeze(-1) * b
    z = torch.cross(x, u, dim=-1)
    return torch.stack([x, u, z], dim=-1)


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 4) quaternions [w, x, y, z] (branch-free)."""
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    w = 0.5 * torch.sqrt(torch.clamp(1 + r00 + r11 + r22, min=1e-8))
    x = 0.5 * torch.sqrt(torch.clamp(1 + r00 - r11 - r22, min=0.0))
    y = 0.5 * torch.sqrt(torch.clamp(1 - r00 + r11 - r22, min=0.0))
    z = 0.5 * torch.sqrt(torch.clamp(1 - r00 - r11 + r22, min=0.0))
    x = x * _sign(R[..., 2, 1] - R[..., 1, 2])
    y = y * _sign(R[..., 0, 2] - R[..., 2, 0])
    z = z * _sign(R[..., 1, 0] - R[..., 0, 1])
    return torch.stack([w, x, y, z], dim=-1)


def _sign(v: torch.Tensor) -> torch.Tensor:
    return torch.where(v >= 0, torch.ones_like(v), -torch.ones_like(v))


def decode(maps: dict[str, torch.Tensor], log_scale_mean: torch.Tensor,
           width: int) -> dict[str, torch.Tensor]:
    """Head maps -> the contract dict for the top :data:`TOP_K` peaks (input pixels)."""
    height = maps["heat"].shape[-2] * STRIDE
    scores, cls, xs, ys, cell = peaks(maps["heat"], TOP_K)
    cx = (xs.to(scores.dtype) + 0.5) * STRIDE
    cy = (ys.to(scores.dtype) + 0.5) * STRIDE
    ltrb = torch.exp(gather(maps["ltrb"], cell).clamp(max=8.0)) * STRIDE
    boxes = torch.stack([cx - ltrb[..., 0], cy - ltrb[..., 1], cx + ltrb[..., 2],
                         cy + ltrb[..., 3]], dim=-1)
    centres = torch.stack([cx, cy], dim=-1) + gather(maps["offset"], cell) * STRIDE
    u, a, b = yaw_frame(gather(maps["up"], cell), centres, width, height)
    bins = gather(maps["bins"], cell)
    k = bins.argmax(-1, keepdim=True)
    resid = torch.gather(gather(maps["resid"], cell), -1, k)[..., 0].clamp(-0.5, 0.5)
    yaw = (k[..., 0].to(scores.dtype) + 0.5 + resid) * (2 * math.pi / BINS)
    R = rotation_from_yaw(u, a, b, yaw)
    logs = gather(maps["logs"], cell) + log_scale_mean[cls]
    scores = scores * (scores >= MIN_SCORE).to(scores.dtype)      # 0 marks an empty slot
    return {"boxes": boxes, "scores": scores, "classes": cls, "centers": centres,
            "rotations": matrix_to_quat(R), "scales": torch.exp(logs.clamp(-4.0, 4.0)),
            "shape_codes": gather(maps["code"], cell).reshape(-1, TOP_K, CODE_DIM)}
