"""PointNet++ set abstraction in plain torch (no custom CUDA ops), device-agnostic.

Semantics follow `pointnet2_ops` (erikwijmans/Pointnet2_PyTorch) as used by the
official LiDARCap encoder:

- farthest point sampling starts at index 0 and repeatedly takes the point
  farthest from the chosen set (first index on ties). As the CUDA op, points with
  |p|^2 <= 1e-3 (within 3.16 cm of the origin, a guard for zero padding) are never
  candidates: only index 0, the fixed start, can be such a point, and when no other
  candidate is left the op returns index 0 again. The input is points - trans, so
  the guard drops the few points closest to the body's offset, as officially.
- ball query returns, per centre, the first `nsample` points (in index order)
  with squared distance < radius**2, padded with the first one found.
- grouping with use_xyz=True concatenates [xyz - centre, features]; group-all
  concatenates the raw xyz. Shared MLPs are 1x1 convolutions without bias +
  BatchNorm + ReLU, followed by a max-pool over the neighbours.

Features are channel-last, (B, N, C), so a 1x1 convolution is an `nn.Linear`
on the last axis (the same weights as Conv2d(k=1) with its (out, in) matrix);
that is the faster layout on CPU. Exact reformulations for speed (tested against
the plain computation): the first layer is applied per point before grouping,
the last ReLU after the max-pool, and at inference each BatchNorm is folded into
its Linear and the grouped activations are processed a few clouds at a time.
"""

from __future__ import annotations

import functools

import torch
from torch import nn

# Work size (centres x points) per chunk of clouds for the ball query on CPU: the
# distance matrix then stays in cache, which made it about 3x faster than one pass.
_CPU_CHUNK_ELEMENTS = 1 << 20
# torch runs an element-wise op on one thread below this many elements.
_SERIAL_GRAIN = 32768
# Rows of grouped activations per chunk in CPU inference (see SetAbstraction).
_CPU_EVAL_ROWS = 1 << 13


def _fused_linear_op():
    try:
        op = torch.ops.mkldnn._linear_pointwise
    except (AttributeError, RuntimeError):
        return None
    return op if torch.backends.mkldnn.is_available() else None


# oneDNN's fused Linear + bias (+ ReLU), the op torch's own CPU compiler emits: on CPU
# inference it skips the separate bias-copy and ReLU passes, about 25 % of a layer in
# float32 and more in bfloat16. It has no backward, so it is only used without autograd.
_FUSED_LINEAR = _fused_linear_op()


@functools.cache
def fused_linear_supported(dtype: torch.dtype) -> bool:
    """Whether the fused op runs in `dtype` on this CPU and agrees with the plain product.

    oneDNN picks its kernels by instruction set at run time: on an AVX2-only CPU (AMD
    Zen 1, for one) it has no bfloat16 inner product and refuses to build one. So the
    answer comes from one small trial per dtype (odd sizes, so that not only an aligned
    special case is checked), cached, instead of catching the error on every call.
    """
    if _FUSED_LINEAR is None:
        return False
    g = torch.Generator().manual_seed(0)
    x, w, b = torch.randn(37, 19, generator=g), torch.randn(23, 19, generator=g), torch.randn(23, generator=g)
    x, w, b = x.to(dtype), w.to(dtype), b.to(dtype)
    # Exact product of the rounded inputs; the tolerance allows the output's rounding.
    want = x.double() @ w.double().t() + b.double()
    tol = 1e-4 if dtype == torch.float32 else 2e-2
    with torch.no_grad(), torch.autocast("cpu", enabled=False):
        for act, ref in (("relu", want.relu()), ("none", want)):
            try:
                got = _FUSED_LINEAR(x, w, b, act, [], "")
            except RuntimeError:
                return False
            if (got.shape != ref.shape or got.dtype != dtype
                    or not torch.allclose(got.double(), ref, rtol=tol, atol=tol)):
                return False
    return True


def linear_act(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, relu: bool = True) -> torch.Tensor:
    """x @ weight.T + bias for 2-D x, then ReLU if `relu`; honours CPU autocast.

    Without autograd on CPU it uses the fused oneDNN op where `fused_linear_supported`
    says this CPU runs it in the compute dtype, else the plain Linear (+ ReLU).
    """
    if (x.device.type == "cpu"
            and not (torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad
                                                  or bias.requires_grad))):
        dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else x.dtype
        if dtype in (torch.float32, torch.bfloat16) and fused_linear_supported(dtype):
            return _FUSED_LINEAR(x.to(dtype), weight.to(dtype), bias.to(dtype),
                                 "relu" if relu else "none", [], "")
    y = nn.functional.linear(x, weight, bias)
    return y.relu_() if relu else y


def max_pool_relu(x: torch.Tensor, dim: int) -> torch.Tensor:
    """relu(max over `dim`) = max over `dim` of relu (ReLU is monotonic), with the ReLU
    on the pooled tensor only: one pass less over the largest activations."""
    if torch.is_grad_enabled() and x.requires_grad:
        # max() routes the gradient to one element through its indices, which trained
        # ~1.7x faster than amax()'s tie-splitting backward (and is what the CUDA
        # max-pool of the reference does).
        return torch.relu(x.max(dim).values)
    return x.amax(dim).relu_()


def _fps_chunk(xyz: torch.Tensor, npoint: int, far: torch.Tensor) -> torch.Tensor:
    b, n, _ = xyz.shape
    coords = [c.contiguous() for c in xyz.float().unbind(-1)]
    out = torch.empty(b, npoint, dtype=torch.long, device=xyz.device)
    # A distance of -1 can never be the farthest (real ones are >= 0) nor shrink by the
    # minimum below: the CUDA op's skip of near-origin points. If every point is skipped,
    # argmax gives 0, as the op's initial best index.
    mag = coords[0] * coords[0] + coords[1] * coords[1] + coords[2] * coords[2]
    dist = torch.where(mag <= 1e-3, -1.0, float("inf"))
    d = torch.empty(b, n, device=xyz.device)
    tmp = torch.empty(b, n, device=xyz.device)
    for i in range(npoint):
        out[:, i:i + 1] = far
        # Preallocated buffers and in-place ops: the loop is bound by passes over (B, N).
        torch.sub(coords[0], coords[0].gather(1, far), out=d)
        d.mul_(d)
        for c in coords[1:]:
            torch.sub(c, c.gather(1, far), out=tmp)
            d.addcmul_(tmp, tmp)
        torch.minimum(dist, d, out=dist)
        far = dist.argmax(-1, keepdim=True)
    return out


def farthest_point_sample(xyz: torch.Tensor, npoint: int,
                          generator: torch.Generator | None = None) -> torch.Tensor:
    """Indices (B, npoint) of farthest point sampling on clouds (B, N, 3).

    Starts at point 0, or at a random point per cloud drawn from `generator`.
    """
    b, n, _ = xyz.shape
    with torch.no_grad():
        if generator is None:
            far = torch.zeros(b, 1, dtype=torch.long, device=xyz.device)
        else:
            far = torch.randint(n, (b, 1), generator=generator,
                                device=generator.device).to(xyz.device)
        if xyz.is_cuda:
            return _fps_chunk(xyz, npoint, far)
        # On CPU, clouds in chunks below torch's parallel grain (32768 elements), so each
        # of the ~10 * npoint small ops runs on one thread: with a second thread, every op
        # ended in a barrier that stalled whenever the other core was busy (up to 10x).
        step = max(1, (_SERIAL_GRAIN - 1) // n)
        return torch.cat([_fps_chunk(xyz[i:i + step], npoint, far[i:i + step]) for i in range(0, b, step)])


def _ball_query_chunk(xyz_t: torch.Tensor, centres: torch.Tensor, radius2: float,
                      ranks: torch.Tensor) -> torch.Tensor:
    b, s, _ = centres.shape
    n = xyz_t.shape[-1]
    d2 = torch.zeros(b, s, n, dtype=centres.dtype, device=centres.device)
    tmp = torch.empty_like(d2)
    for k in range(3):
        # Direct differences, as the reference kernel: |a|^2 + |b|^2 - 2ab would
        # move points across the radius by rounding.
        torch.sub(centres[:, :, k:k + 1], xyz_t[:, None, k], out=tmp)
        d2.addcmul_(tmp, tmp)
    inside = d2 < radius2
    # count[j] = number of in-radius points among 0..j; the k-th one found is the
    # first j where the count reaches k.
    count = inside.cumsum(-1, dtype=ranks.dtype)
    idx = torch.searchsorted(count, ranks.expand(b, s, -1).contiguous())
    first = idx[..., :1]
    first = torch.where(first < n, first, torch.zeros_like(first))
    return torch.where(idx < n, idx, first)


def ball_query(xyz: torch.Tensor, centres: torch.Tensor, radius: float, nsample: int) -> torch.Tensor:
    """Indices (B, S, nsample) of the first `nsample` points of `xyz` (B, N, 3) within
    `radius` of each centre (B, S, 3), in index order, padded with the first one.

    A centre with no point in range gets index 0 (as the reference op).
    """
    b, n, _ = xyz.shape
    s = centres.shape[1]
    with torch.no_grad():
        xyz_t = xyz.float().transpose(1, 2).contiguous()
        centres = centres.float().contiguous()
        rank_dtype = torch.int16 if n < 2 ** 15 else torch.int32
        ranks = torch.arange(1, nsample + 1, dtype=rank_dtype, device=xyz.device)
        chunk = b if xyz.is_cuda else max(1, _CPU_CHUNK_ELEMENTS // max(1, s * n))
        radius2 = float(radius) ** 2
        parts = [_ball_query_chunk(xyz_t[i:i + chunk], centres[i:i + chunk], radius2, ranks)
                 for i in range(0, b, chunk)]
        idx = torch.cat(parts) if len(parts) > 1 else parts[0]
        return idx.long()


def gather_points(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """values (B, N, C) gathered by idx (B, ...) -> (B, ..., C)."""
    b, n, c = values.shape
    offset = (torch.arange(b, device=idx.device) * n).view(b, *([1] * (idx.dim() - 1)))
    flat = values.reshape(b * n, c).index_select(0, (idx + offset).reshape(-1))
    return flat.reshape(*idx.shape, c)


def group(xyz: torch.Tensor, centres: torch.Tensor, features: torch.Tensor | None,
          idx: torch.Tensor) -> torch.Tensor:
    """Grouped input (B, S, nsample, 3 + C): [xyz - centre, features] (use_xyz=True).

    The set-abstraction layer computes the same thing more cheaply (see
    `SetAbstraction`); this is the plain form.
    """
    rel = gather_points(xyz, idx) - centres[:, :, None, :]
    if features is None:
        return rel
    return torch.cat([rel, gather_points(features, idx)], dim=-1)


def _distinct_per_row(values: torch.Tensor) -> torch.Tensor:
    """Number of distinct entries along the last axis of an integer tensor."""
    s = values.sort(dim=-1).values
    return 1 + (s[..., 1:] != s[..., :-1]).sum(-1)


def grouping_statistics(points: torch.Tensor, levels: list[dict]) -> list[dict]:
    """How the set abstractions of `levels` (as `PointNet2Encoder`) group clouds (M, N, 3).

    Per level with centres: the mean number of distinct input points per cloud (copies of
    a point, as the 512-point rule pads short crops with, count once), of distinct centres
    (farthest point sampling on a cloud with fewer distinct points than centres repeats
    them), of distinct points per ball-query group (the query pads a group with copies of
    its first point), and the shares of groups with a single distinct point and of padded
    neighbour slots. These say how much of the encoder sees real structure on small crops.
    """
    out = []
    xyz = points.float()
    with torch.no_grad():
        for spec in levels:
            if spec.get("npoint") is None:
                break
            # Copies are exact (the same float triple), so a point's identity is its coordinates.
            _, ident = torch.unique(xyz.reshape(-1, 3), dim=0, return_inverse=True)
            ident = ident.reshape(xyz.shape[:2])
            centre_idx = farthest_point_sample(xyz, spec["npoint"])
            centres = gather_points(xyz, centre_idx)
            idx = ball_query(xyz, centres, spec["radius"], spec["nsample"])
            per_group = _distinct_per_row(torch.gather(ident[:, None, :].expand(-1, idx.shape[1], -1), 2, idx))
            out.append({"npoint": spec["npoint"], "radius": spec["radius"], "nsample": spec["nsample"],
                        "distinct_input_points": float(_distinct_per_row(ident).float().mean()),
                        "distinct_centres": float(_distinct_per_row(torch.gather(ident, 1, centre_idx)).float().mean()),
                        "distinct_per_group": float(per_group.float().mean()),
                        "single_point_groups": float((per_group == 1).float().mean()),
                        "padded_slots": float(1.0 - per_group.float().mean() / spec["nsample"])})
            xyz = centres
    return out


class SharedMLP(nn.Module):
    """Per-point Linear (no bias) + BatchNorm + ReLU layers on the last axis.

    In eval mode each BatchNorm is folded into its Linear (one addmm per layer).
    """

    def __init__(self, channels: list[int]) -> None:
        super().__init__()
        self.linears = nn.ModuleList(nn.Linear(i, o, bias=False) for i, o in zip(channels[:-1], channels[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm1d(o) for o in channels[1:])

    def _folded(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        norm = self.norms[i]
        scale = norm.weight * torch.rsqrt(norm.running_var + norm.eps)
        return self.linears[i].weight * scale[:, None], norm.bias - norm.running_mean * scale

    def first_affine(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Layer 0 as (weight, bias): the bare Linear in training, BatchNorm folded in at eval."""
        return (self.linears[0].weight, None) if self.training else self._folded(0)

    def forward(self, x: torch.Tensor, first_linear_done: bool = False, relu_last: bool = True) -> torch.Tensor:
        """x (..., C_in) -> (..., C_out).

        With `first_linear_done`, x is already layer 0 applied with `first_affine()`;
        `relu_last=False` leaves the last ReLU to the caller (see `max_pool_relu`).
        """
        shape = x.shape
        x = x.reshape(-1, shape[-1])
        last = len(self.linears) - 1
        for i in range(len(self.linears)):
            skip = i == 0 and first_linear_done
            relu = relu_last or i < last
            if self.training:
                x = self.norms[i](x if skip else self.linears[i](x))
                # In place is safe: BatchNorm's backward needs its input, not its output.
                x = x.relu_() if relu else x
            elif skip:
                x = x.relu_() if relu else x
            else:
                x = linear_act(x, *self._folded(i), relu=relu)
        return x.reshape(*shape[:-1], x.shape[-1])


class SetAbstraction(nn.Module):
    """One set-abstraction level: FPS centres, ball-query groups, shared MLP, max-pool.

    `npoint=None` is the group-all level (one group of every point, raw xyz).
    """

    def __init__(self, in_channels: int, mlp: list[int], npoint: int | None = None,
                 radius: float | None = None, nsample: int | None = None) -> None:
        super().__init__()
        if npoint is not None and (radius is None or nsample is None):
            raise ValueError("SetAbstraction: radius and nsample are required with npoint")
        self.npoint, self.radius, self.nsample = npoint, radius, nsample
        self.in_channels = in_channels
        self.mlp = SharedMLP([in_channels + 3, *mlp])
        self.out_channels = mlp[-1]

    def _pool(self, per_point: torch.Tensor, per_centre: torch.Tensor | None,
              idx: torch.Tensor | None) -> torch.Tensor:
        if idx is None:
            return max_pool_relu(self.mlp(per_point, first_linear_done=True, relu_last=False), dim=1)
        pre = gather_points(per_point, idx) - per_centre[:, :, None, :]
        return max_pool_relu(self.mlp(pre, first_linear_done=True, relu_last=False), dim=2)

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None,
                generator: torch.Generator | None = None) -> tuple[torch.Tensor | None, torch.Tensor]:
        """xyz (B, N, 3), features (B, N, C) or None -> centres (B, S, 3) or None, (B, S, C_out)."""
        x = xyz if features is None else torch.cat([xyz, features], dim=-1)
        weight, bias = self.mlp.first_affine()
        # The first layer is linear in [x_j - c, f_j] = [x_j, f_j] - [c, 0]: apply it
        # once per source point and once per centre, then gather, instead of once
        # per (centre, neighbour) pair (N rows instead of S * nsample).
        per_point = nn.functional.linear(x, weight, bias)
        if self.npoint is None:
            centres = per_centre = idx = None
            rows = xyz.shape[1]
        else:
            centres = gather_points(xyz, farthest_point_sample(xyz, self.npoint, generator))
            idx = ball_query(xyz, centres, self.radius, self.nsample)
            per_centre = centres @ weight[:, :3].t()
            rows = self.npoint * self.nsample
        b = xyz.shape[0]
        step = max(1, _CPU_EVAL_ROWS // rows)
        if self.training or xyz.is_cuda or step >= b:
            return centres, self._pool(per_point, per_centre, idx)
        # Inference on CPU: a few clouds at a time keeps the activations in cache.
        parts = [self._pool(per_point[i:i + step],
                            None if per_centre is None else per_centre[i:i + step],
                            None if idx is None else idx[i:i + step])
                 for i in range(0, b, step)]
        return centres, torch.cat(parts)


class PointNet2Encoder(nn.Module):
    """Per-frame PointNet++ encoder: clouds (M, N, 3) -> features (M, C)."""

    def __init__(self, levels: list[dict] | None = None) -> None:
        """`levels`: dicts with keys npoint, radius, nsample, mlp (the last without npoint)."""
        super().__init__()
        levels = levels if levels is not None else PAPER_LEVELS
        self.levels = nn.ModuleList()
        c = 0
        for spec in levels:
            sa = SetAbstraction(c, list(spec["mlp"]), spec.get("npoint"), spec.get("radius"),
                                spec.get("nsample"))
            self.levels.append(sa)
            c = sa.out_channels
        self.out_channels = c

    def forward(self, points: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        xyz, feats = points, None
        for sa in self.levels:
            xyz, feats = sa(xyz, feats, generator)
        return feats


class PointNetEncoder(nn.Module):
    """Plain PointNet (shared MLP on xyz + global max-pool, no T-nets): a cheap baseline."""

    def __init__(self, mlp: list[int] | None = None) -> None:
        super().__init__()
        mlp = list(mlp) if mlp is not None else [64, 128, 1024]
        self.mlp = SharedMLP([3, *mlp])
        self.out_channels = mlp[-1]

    def forward(self, points: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return max_pool_relu(self.mlp(points, relu_last=False), dim=1)


# The official encoder (lidarcap.md §3.1).
PAPER_LEVELS = [
    {"npoint": 256, "radius": 0.2, "nsample": 32, "mlp": [64, 64, 128]},
    {"npoint": 128, "radius": 0.4, "nsample": 32, "mlp": [128, 128, 256]},
    {"mlp": [256, 512, 1024]},
]
