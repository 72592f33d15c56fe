"""OmniD's image-based bird's-eye-view encoder (Mao et al. 2025), sized for a 2-core CPU.

Per observation frame:

1. Every view's RGB image (centre crop at inference, random crop in training, the intrinsics
   shifted with the crop) goes through one shared GroupNorm ResNet (`backbone`, stride 4), then a
   1x1 conv (`value`) to value_dim channels, split into `heads` slices.
2. A grid of nx x ny BEV queries over the workspace's [x0, x1] x [y0, y1] (query q = (i, j), centre
   x_i = x0 + (i + 0.5)(x1 - x0)/nx, y_j likewise; q = j * nx + i), each with `anchors` 3-D points
   at heights z_a = z0 + (a + 0.5)(z1 - z0)/anchors.
3. Each anchor is projected into each view with **that frame's** intrinsics and extrinsics
   (camera_from_world = inverse of the world-from-camera transform, OpenCV pinhole, pixel (u, v)
   with centres at integers): p = R^T (X - t); valid iff p_z > 1e-3 and the normalized position
   u_n = (u + 0.5) / W, v_n = (v + 0.5) / H lies in [0, 1] (W x H: the cropped image).
4. OFG blocks. Cross-attention: from q + query_embed, a linear layer gives image-space offsets
   (normalized units) and another the attention logits, per head, view, anchor and point. For each
   (query, head, anchor) the logits are softmaxed over the valid views x points; each point reads
   the head's value map bilinearly at (u_n + du, v_n + dv), zero outside the map, pixel = u_n W_f -
   0.5 (grid_sample's align_corners=False); the weighted sum over views and points is summed over
   the anchors and divided by the number of anchors seen by at least one view (an anchor no view
   sees contributes nothing). Heads are concatenated, then `out` (Linear). Then
   q = LN1(q + cross(q)); [q = LN2(q + selfattn(q + query_embed)) when self_attention];
   q = LN3(q + FFN(q)), FFN = Linear(d, ffn) -> ReLU -> Linear(ffn, d).
5. The BEV map [d, ny, nx] is reduced by two (conv 3x3 stride 2 + GroupNorm + ReLU) layers and
   flattened; `fc` maps it to `feature_dim`.

docs/training.md lists every tensor name and size.
"""
import torch
import torch.nn.functional as F
from torch import nn

from . import bev_kernels
from .encoders import ResNetBackbone, group_count

EPS_Z = 1e-3


def bev_reference_points(cfg) -> torch.Tensor:
    """(Q, A, 3) world points of the anchors, q = j * nx + i."""
    b = cfg
    xs = b.bounds_min[0] + (torch.arange(b.nx, dtype=torch.float32) + 0.5) * (b.bounds_max[0] - b.bounds_min[0]) / b.nx
    ys = b.bounds_min[1] + (torch.arange(b.ny, dtype=torch.float32) + 0.5) * (b.bounds_max[1] - b.bounds_min[1]) / b.ny
    zs = b.bounds_min[2] + (torch.arange(b.anchors, dtype=torch.float32) + 0.5) * (b.bounds_max[2] - b.bounds_min[2]) / b.anchors
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    q = torch.stack([xx.reshape(-1), yy.reshape(-1)], dim=-1)  # (Q, 2)
    pts = torch.cat([q[:, None, :].expand(-1, b.anchors, 2),
                     zs[None, :, None].expand(q.shape[0], -1, 1)], dim=-1)
    return pts


def project(points: torch.Tensor, camera: torch.Tensor, width: int, height: int):
    """points (Q, A, 3) world; camera (N, V, 20) = fx fy cx cy + row-major world-from-camera 4x4
    for an image of width x height -> normalized (u_n, v_n) (N, V, Q, A, 2) and valid (N, V, Q, A)."""
    k = camera[..., :4]
    e = camera[..., 4:].reshape(camera.shape[:-1] + (4, 4))
    r, t = e[..., :3, :3], e[..., :3, 3]
    # p_cam = R^T (X - t), for every point.
    d = points.reshape(1, 1, -1, 3) - t[:, :, None, :]                 # (N, V, QA, 3)
    p = torch.einsum("nvji,nvpj->nvpi", r, d)                           # R^T d
    z = p[..., 2]
    safe = torch.where(z > EPS_Z, z, torch.ones_like(z))
    u = k[..., 0, None] * p[..., 0] / safe + k[..., 2, None]
    v = k[..., 1, None] * p[..., 1] / safe + k[..., 3, None]
    un, vn = (u + 0.5) / width, (v + 0.5) / height
    valid = (z > EPS_Z) & (un >= 0) & (un <= 1) & (vn >= 0) & (vn <= 1)
    shape = camera.shape[:2] + points.shape[:2]
    return torch.stack([un, vn], dim=-1).reshape(shape + (2,)), valid.reshape(shape)


def deformable_sample_reference(value: torch.Tensor, loc: torch.Tensor, w: torch.Tensor, heads: int) -> torch.Tensor:
    """deformable_sample in PyTorch operations: grid_sample, then one batched mat-vec per (sample,
    head, query) over views, anchors and points. The fallback where the fused kernel is missing."""
    n, v, c, hf, wf = value.shape
    dh = c // heads
    nq, a, p = loc.shape[1], loc.shape[4], loc.shape[5]
    grid = (2 * loc - 1).permute(0, 3, 2, 1, 4, 5, 6).reshape(n * v * heads, nq, a * p, 2)
    s = F.grid_sample(value.reshape(n * v * heads, dh, hf, wf), grid, mode="bilinear", padding_mode="zeros",
                      align_corners=False)
    # (N V H dh Q AP) -> (N H Q dh V AP)
    s = s.reshape(n, v, heads, dh, nq, a * p).permute(0, 2, 4, 3, 1, 5).reshape(n * heads * nq, dh, v * a * p)
    out = torch.bmm(s, w.permute(0, 2, 1, 3, 4, 5).reshape(n * heads * nq, v * a * p, 1))
    return out.reshape(n, heads, nq, dh).permute(0, 2, 1, 3)


class _FusedSample(torch.autograd.Function):
    """csrc/bev_sample.cc as an autograd function (its forward and its exact backward)."""

    @staticmethod
    def forward(ctx, value, loc, w, heads):
        n, v, c, hf, wf = value.shape
        dh, nq = c // heads, loc.shape[1]
        table = value.detach().reshape(n, v, heads, dh, hf * wf).permute(0, 1, 2, 4, 3).contiguous()
        locp = loc.detach().permute(0, 2, 1, 3, 4, 5, 6).contiguous()
        wp = w.detach().permute(0, 2, 1, 3, 4, 5).contiguous()
        k = wp[0, 0, 0].numel()
        out = torch.empty(n, heads, nq, dh)
        dims = (n, v, heads, hf, wf, dh, nq, k)
        bev_kernels.forward(table, locp, wp, out, dims)
        ctx.save_for_backward(table, locp, wp)
        ctx.dims, ctx.value_shape = dims, value.shape
        return out.permute(0, 2, 1, 3)

    @staticmethod
    def backward(ctx, gout):
        table, locp, wp = ctx.saved_tensors
        n, v, heads, hf, wf, dh, nq, k = ctx.dims
        g = gout.permute(0, 2, 1, 3).contiguous()
        gtable = torch.zeros_like(table)
        gloc = torch.empty_like(locp)
        gw = torch.empty_like(wp)
        bev_kernels.backward(table, locp, wp, g, gtable, gloc, gw, ctx.dims)
        gvalue = gtable.permute(0, 1, 2, 4, 3).reshape(ctx.value_shape)
        return gvalue, gloc.permute(0, 2, 1, 3, 4, 5, 6), gw.permute(0, 2, 1, 3, 4, 5), None


def deformable_sample(value: torch.Tensor, loc: torch.Tensor, w: torch.Tensor, heads: int) -> torch.Tensor:
    """The attention-weighted sum of bilinear samples: value (N, V, C, Hf, Wf), C = heads * dh;
    loc (N, Q, H, V, A, P, 2) normalized (u, v); w (N, Q, H, V, A, P) -> (N, Q, H, dh).

    out[n, q, h] = sum over v, a, p of w * bilinear(value[n, v, h-th slice], loc), with
    grid_sample's align_corners=False convention (pixel = u W_f - 0.5) and zeros outside the map.
    On CPU float32 it runs the fused kernel (csrc/bev_sample.cc, compiled on first use): no tensor of
    samples is made and the backward pass is one sweep (under a TorchScript trace it is grid_sample:
    the exported module carries no kernel). grid_sample, its CPU backward and the
    permutes of the sample tensor were half of a BEV training step (omnid_train.bev_profile)."""
    # A TorchScript trace (omnid_train.export_torchscript) records PyTorch operations only.
    if (value.dtype == torch.float32 and value.device.type == "cpu" and loc.dtype == torch.float32
            and not torch.jit.is_tracing() and bev_kernels.available()):
        return _FusedSample.apply(value, loc, w, heads)
    return deformable_sample_reference(value, loc, w, heads)


class DeformableCrossAttention(nn.Module):
    def __init__(self, d: int, value_dim: int, heads: int, views: int, anchors: int, points: int):
        super().__init__()
        self.d, self.heads, self.views, self.anchors, self.points = d, heads, views, anchors, points
        self.value_dim = value_dim
        n = heads * views * anchors * points
        self.offsets = nn.Linear(d, n * 2)
        self.weights = nn.Linear(d, n)
        self.out = nn.Linear(value_dim, d)
        self.trace = None  # a list: forward appends its sampling locations and weights (bev_attention.py)
        nn.init.zeros_(self.offsets.weight)
        nn.init.zeros_(self.weights.weight)
        nn.init.zeros_(self.weights.bias)
        with torch.no_grad():
            # Points start on small rings around the projected anchor, a direction per head.
            ang = torch.arange(heads, dtype=torch.float32) * (2 * torch.pi / heads)
            ring = 0.02 * (torch.arange(points, dtype=torch.float32) + 1)
            off = torch.stack([torch.cos(ang)[:, None] * ring[None], torch.sin(ang)[:, None] * ring[None]], -1)
            off = off[:, None, None].expand(heads, views, anchors, points, 2)
            self.offsets.bias.copy_(off.reshape(-1))

    def forward(self, q: torch.Tensor, pos: torch.Tensor, value: torch.Tensor, ref: torch.Tensor,
                valid: torch.Tensor) -> torch.Tensor:
        """q (N, Q, d); pos (Q, d); value (N, V, value_dim, Hf, Wf); ref (N, V, Q, A, 2) normalized;
        valid (N, V, Q, A) -> (N, Q, d)."""
        n, nq, d = q.shape
        h, v, a, p = self.heads, self.views, self.anchors, self.points
        dh = self.value_dim // h
        qp = q + pos
        off = self.offsets(qp).reshape(n, nq, h, v, a, p, 2)
        logits = self.weights(qp).reshape(n, nq, h, v, a, p)
        # Sampling locations in normalized image units (N, Q, H, V, A, P, 2).
        loc = ref.permute(0, 2, 1, 3, 4)[:, :, None, :, :, None, :] + off
        # Softmax over views x points per (query, head, anchor), invalid views masked out.
        ok = valid.permute(0, 2, 1, 3)                                           # (N, Q, V, A)
        mask = ok[:, :, None, :, :, None].expand(n, nq, h, v, a, p)
        lg = logits.masked_fill(~mask, -1e30).permute(0, 1, 2, 4, 3, 5).reshape(n, nq, h, a, v * p)
        w = torch.softmax(lg, dim=-1).reshape(n, nq, h, a, v, p).permute(0, 1, 2, 4, 3, 5)
        w = w * mask
        seen = ok.any(dim=2).sum(dim=-1).clamp(min=1).to(q.dtype)               # (N, Q)
        w = w / seen[:, :, None, None, None, None]                             # (N, Q, H, V, A, P)
        if self.trace is not None:
            self.trace.append({"loc": loc.detach(), "weight": w.detach(), "valid": ok.detach()})
        out = deformable_sample(value, loc, w, h)                                 # (N, Q, H, dh)
        out = out.reshape(n * nq, h * dh)
        return self.out(out).reshape(n, nq, d)


class OfgBlock(nn.Module):
    def __init__(self, d, value_dim, heads, views, anchors, points, ffn, self_attention):
        super().__init__()
        self.cross = DeformableCrossAttention(d, value_dim, heads, views, anchors, points)
        self.norm1 = nn.LayerNorm(d)
        self.self_attention = self_attention
        if self_attention:
            self.self_attn = nn.MultiheadAttention(d, heads, batch_first=True)
            self.norm2 = nn.LayerNorm(d)
        self.ffn = nn.Sequential(nn.Linear(d, ffn), nn.ReLU(), nn.Linear(ffn, d))
        self.norm3 = nn.LayerNorm(d)

    def forward(self, q, pos, value, ref, valid):
        q = self.norm1(q + self.cross(q, pos, value, ref, valid))
        if self.self_attention:
            k = q + pos
            q = self.norm2(q + self.self_attn(k, k, q, need_weights=False)[0])
        return self.norm3(q + self.ffn(q))


class BevEncoder(nn.Module):
    """(N, V, 3, ch, cw) images in [0, 1] and (N, V, 20) cameras of the cropped images -> (N, F)."""

    def __init__(self, cfg, views: int):
        super().__init__()
        b = cfg
        self.cfg = b
        self.backbone = ResNetBackbone(b.backbone_widths)
        d = b.query_dim
        self.value = nn.Conv2d(self.backbone.out_channels, b.value_dim, 1)
        nq = b.nx * b.ny
        self.query_embed = nn.Parameter(torch.randn(nq, d) * 0.02)
        self.blocks = nn.ModuleList([OfgBlock(d, b.value_dim, b.heads, views, b.anchors, b.points, b.ffn_dim, b.self_attention)
                                     for _ in range(b.blocks)])
        layers, cin = [], d
        for c in b.reduce_channels:
            layers += [nn.Conv2d(cin, c, 3, stride=2, padding=1), nn.GroupNorm(group_count(c), c), nn.ReLU()]
            cin = c
        self.reduce = nn.Sequential(*layers)
        hh, ww = b.ny, b.nx
        for _ in b.reduce_channels:
            hh, ww = (hh + 1) // 2, (ww + 1) // 2
        self.fc = nn.Linear(cin * hh * ww, b.feature_dim)
        self.register_buffer("ref_points", bev_reference_points(b), persistent=False)
        self.out_dim = b.feature_dim

    def bev(self, images: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
        """The BEV map (N, d, ny, nx)."""
        n, v = images.shape[:2]
        feat = self.value(self.backbone(images.reshape((n * v,) + images.shape[2:])))
        value = feat.reshape((n, v) + feat.shape[1:])
        ref, valid = project(self.ref_points, camera, images.shape[-1], images.shape[-2])
        q = self.query_embed[None].expand(n, -1, -1)
        for blk in self.blocks:
            q = blk(q, self.query_embed, value, ref, valid)
        return q.transpose(1, 2).reshape(n, -1, self.cfg.ny, self.cfg.nx)

    def forward(self, images: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
        return self.fc(self.reduce(self.bev(images, camera)).flatten(1))


def crop_views(images: torch.Tensor, camera: torch.Tensor, crop_h: int, crop_w: int, random: bool,
               generator=None):
    """images u8 (N, V, H, W, 3), camera (N, V, 20) -> cropped float (N, V, 3, ch, cw) in [0, 1] and
    the cameras with the principal point moved by the crop's corner (cx - left, cy - top)."""
    n, v, h, w, _ = images.shape
    if random:
        top = torch.randint(0, h - crop_h + 1, (n, v), generator=generator)
        left = torch.randint(0, w - crop_w + 1, (n, v), generator=generator)
    else:
        top = torch.full((n, v), (h - crop_h) // 2, dtype=torch.long)
        left = torch.full((n, v), (w - crop_w) // 2, dtype=torch.long)
    rows = top[..., None] + torch.arange(crop_h)
    cols = left[..., None] + torch.arange(crop_w)
    ni = torch.arange(n)[:, None, None, None]
    vi = torch.arange(v)[None, :, None, None]
    out = images[ni, vi, rows[:, :, :, None], cols[:, :, None, :]]              # (N, V, ch, cw, 3)
    x = out.permute(0, 1, 4, 2, 3).to(torch.float32) / 255.0
    cam = camera.clone().to(torch.float32)
    cam[..., 2] -= left.to(torch.float32)
    cam[..., 3] -= top.to(torch.float32)
    return x, cam
