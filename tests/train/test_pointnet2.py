"""train.pointnet2 against naive numpy FPS / ball query and a plain grouped MLP."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from tests.fixtures.models import human_like_clouds, one_torch_thread  # noqa: F401
from train import pointnet2 as pn2
from train.pointnet2 import (PointNet2Encoder, PointNetEncoder, SetAbstraction, ball_query,
                             farthest_point_sample, gather_points, group)


def _naive_fps(points, npoint, start=0):
    """The pointnet2_ops CUDA kernel's loop in float32: points with |p|^2 <= 1e-3 are
    skipped as candidates (their running distance never updated); the best starts at -1,
    index 0; ties keep the first index (each of the <= 512 threads holds one point, and
    the reduction prefers the lower thread)."""
    p = np.asarray(points, dtype=np.float32)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    candidate = ~(x * x + y * y + z * z <= np.float32(1e-3))
    temp = np.full(len(p), 1e10, dtype=np.float32)
    chosen = [start]
    for _ in range(npoint - 1):
        x1, y1, z1 = p[chosen[-1]]
        d = (x - x1) * (x - x1) + (y - y1) * (y - y1) + (z - z1) * (z - z1)
        temp[candidate] = np.minimum(d, temp)[candidate]
        best, besti = np.float32(-1), 0
        for k in np.flatnonzero(candidate):
            if temp[k] > best:
                best, besti = temp[k], int(k)
        chosen.append(besti)
    return chosen


def _naive_ball_query(points, centres, radius, nsample):
    out = np.zeros((len(centres), nsample), dtype=np.int64)
    for i, c in enumerate(centres):
        found = np.flatnonzero(((points - c) ** 2).sum(1) < radius ** 2)[:nsample].tolist()
        if found:
            out[i] = found + [found[0]] * (nsample - len(found))
    return out


def test_fps_matches_naive_numpy_with_duplicates():
    clouds = human_like_clouds(6)
    idx = farthest_point_sample(torch.tensor(clouds, dtype=torch.float32), 256).numpy()
    for b in range(len(clouds)):
        assert idx[b].tolist() == _naive_fps(clouds[b].astype(np.float32).astype(np.float64), 256)
    # 70 clouds of 512 points: more than one CPU chunk.
    many = human_like_clouds(70, seed=9)
    idx = farthest_point_sample(torch.tensor(many, dtype=torch.float32), 16).numpy()
    for b in range(len(many)):
        assert idx[b].tolist() == _naive_fps(many[b].astype(np.float32).astype(np.float64), 16)


def test_fps_never_picks_near_origin_points_as_the_cuda_op():
    """Clouds shrunk so that many points (duplicates included) lie within 3.16 cm of the
    origin, index 0 among them: only the fixed start may be one of them."""
    clouds = human_like_clouds(4, n_out=128, seed=3) * 0.12
    clouds[:, 0] = [0.01, 0.0, 0.02]                 # the start itself near the origin
    small = (clouds.astype(np.float32) ** 2).sum(-1) <= 1e-3
    assert small.mean() > 0.2
    idx = farthest_point_sample(torch.tensor(clouds, dtype=torch.float32), 64).numpy()
    for b in range(len(clouds)):
        assert idx[b].tolist() == _naive_fps(clouds[b], 64)
        assert idx[b, 0] == 0 and not small[b, idx[b, 1:]].any()
    # More centres than candidates: once all are taken, the first candidate comes again;
    # with no candidate at all, index 0 every time.
    few = np.zeros((2, 8, 3), dtype=np.float32)
    few[0, 3], few[0, 5] = [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]
    got = farthest_point_sample(torch.tensor(few), 5).numpy()
    assert got[0].tolist() == _naive_fps(few[0], 5) == [0, 5, 3, 3, 3]
    assert got[1].tolist() == _naive_fps(few[1], 5) == [0, 0, 0, 0, 0]


def test_fps_seeded_start():
    clouds = human_like_clouds(4, seed=1)
    g = torch.Generator().manual_seed(7)
    starts = torch.randint(512, (4, 1), generator=torch.Generator().manual_seed(7))[:, 0].tolist()
    idx = farthest_point_sample(torch.tensor(clouds, dtype=torch.float32), 64, generator=g).numpy()
    for b in range(4):
        assert idx[b].tolist() == _naive_fps(clouds[b], 64, start=starts[b])
    idx2 = farthest_point_sample(torch.tensor(clouds, dtype=torch.float32), 64,
                                 generator=torch.Generator().manual_seed(7)).numpy()
    np.testing.assert_array_equal(idx, idx2)


def test_fps_picks_extremes_on_a_line():
    # Points on a line: after 0 (at x=0) the farthest is x=10, then the middle.
    xs = torch.tensor([[0.0, 3.0, 10.0, 5.0, 4.9]])
    pts = torch.stack([xs, torch.zeros_like(xs), torch.zeros_like(xs)], -1)
    assert farthest_point_sample(pts, 3)[0].tolist() == [0, 2, 3]


def test_ball_query_matches_brute_force():
    # 20 clouds: more than one CPU chunk, so the chunked path is exercised.
    clouds = human_like_clouds(20, seed=2)
    pts = torch.tensor(clouds, dtype=torch.float32)
    centres = gather_points(pts, farthest_point_sample(pts, 256))
    for radius, nsample in [(0.2, 32), (0.4, 32), (0.05, 8)]:
        idx = ball_query(pts, centres, radius, nsample).numpy()
        p64 = pts.double().numpy()
        c64 = centres.double().numpy()
        for b in range(len(clouds)):
            ref = _naive_ball_query(p64[b], c64[b], radius, nsample)
            d2 = ((c64[b][:, None] - p64[b][None]) ** 2).sum(-1)
            # Rows with a point within float32 rounding of the sphere are ambiguous.
            ok = ~(np.abs(d2 - radius ** 2) < 1e-6).any(1)
            np.testing.assert_array_equal(idx[b][ok], ref[ok])
            assert ok.mean() > 0.9


def test_ball_query_empty_ball_gives_index_zero_and_padding_by_hand():
    pts = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [0.05, 0, 0], [5.0, 0, 0], [0.01, 0, 0]]])
    centres = torch.tensor([[[0.0, 0, 0], [100.0, 0, 0], [1.0, 0, 0]]])
    idx = ball_query(pts, centres, 0.1, 4)[0].tolist()
    assert idx[0] == [0, 2, 4, 0]   # in index order, padded with the first found
    assert idx[1] == [0, 0, 0, 0]   # nothing in range
    assert idx[2] == [1, 1, 1, 1]
    # Strict inequality: a point exactly on the sphere is outside.
    on = torch.tensor([[[0.0, 0, 0], [0.5, 0, 0]]])
    assert ball_query(on, on[:, :1], 0.5, 2)[0, 0].tolist() == [0, 0]


def test_group_relative_xyz_then_features():
    g = torch.Generator().manual_seed(0)
    xyz = torch.randn(2, 10, 3, generator=g)
    feats = torch.randn(2, 10, 4, generator=g)
    centres = xyz[:, :3]
    idx = torch.randint(10, (2, 3, 5), generator=g)
    out = group(xyz, centres, feats, idx)
    assert out.shape == (2, 3, 5, 7)
    for b in range(2):
        for s in range(3):
            for k in range(5):
                j = idx[b, s, k]
                torch.testing.assert_close(out[b, s, k, :3], xyz[b, j] - centres[b, s])
                torch.testing.assert_close(out[b, s, k, 3:], feats[b, j])


def _plain_sa(sa, xyz, feats, training):
    """Set abstraction done the textbook way: group, then Linear/BN/ReLU per row, max."""
    if sa.npoint is None:
        x = xyz if feats is None else torch.cat([xyz, feats], -1)
        pool_dim = 1
    else:
        centres = gather_points(xyz, farthest_point_sample(xyz, sa.npoint))
        x = group(xyz, centres, feats, ball_query(xyz, centres, sa.radius, sa.nsample))
        pool_dim = 2
    shape = x.shape[:-1]
    x = x.reshape(-1, x.shape[-1])
    for lin, bn in zip(sa.mlp.linears, sa.mlp.norms):
        x = F.batch_norm(x @ lin.weight.t(), bn.running_mean.clone(), bn.running_var.clone(),
                         bn.weight, bn.bias, training=training, eps=bn.eps)
        x = torch.relu(x)
    return x.reshape(*shape, -1).amax(pool_dim)


@pytest.mark.parametrize("training", [True, False])
def test_set_abstraction_equals_plain_grouped_mlp(training):
    torch.manual_seed(0)
    pts = torch.tensor(human_like_clouds(6, seed=3), dtype=torch.float32)
    sa1 = SetAbstraction(0, [16, 16, 32], npoint=64, radius=0.2, nsample=32)
    sa2 = SetAbstraction(32, [32, 64], npoint=32, radius=0.4, nsample=16)
    sa3 = SetAbstraction(64, [64, 128])
    for sa in (sa1, sa2, sa3):
        for bn in sa.mlp.norms:  # non-trivial affine and running statistics
            bn.weight.data.uniform_(0.5, 1.5)
            bn.bias.data.uniform_(-0.2, 0.2)
            bn.running_mean.uniform_(-0.1, 0.1)
            bn.running_var.uniform_(0.5, 2.0)
        sa.train(training)
    with torch.no_grad():
        c1, f1 = sa1(pts, None)
        ref1 = _plain_sa(sa1, pts, None, training)
        torch.testing.assert_close(f1, ref1, atol=1e-4, rtol=1e-4)
        c2, f2 = sa2(c1, f1)
        torch.testing.assert_close(f2, _plain_sa(sa2, c1, f1, training), atol=1e-4, rtol=1e-4)
        c3, f3 = sa3(c2, f2)
        assert c3 is None
        torch.testing.assert_close(f3, _plain_sa(sa3, c2, f2, training), atol=1e-4, rtol=1e-4)


def test_eval_chunking_does_not_change_the_result_or_gradients(monkeypatch):
    import train.pointnet2 as p2
    torch.manual_seed(0)
    enc = PointNet2Encoder().eval()   # eval mode: folded BatchNorm, clouds in chunks
    pts = torch.tensor(human_like_clouds(5, seed=4), dtype=torch.float32)

    def run():
        enc.zero_grad()
        out = enc(pts)
        out.square().sum().backward()
        return out.detach(), [p.grad.clone() for p in enc.parameters()]

    chunked, g_chunked = run()
    monkeypatch.setattr(p2, "_CPU_EVAL_ROWS", 1 << 30)
    whole, g_whole = run()
    torch.testing.assert_close(chunked, whole, atol=1e-5, rtol=1e-5)
    for a, b in zip(g_chunked, g_whole):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)


def test_paper_encoder_shapes_and_gradients():
    torch.manual_seed(0)
    enc = PointNet2Encoder()
    assert [sa.npoint for sa in enc.levels] == [256, 128, None]
    assert [sa.radius for sa in enc.levels] == [0.2, 0.4, None]
    assert [lin.weight.shape[1] for lin in enc.levels[0].mlp.linears] == [3, 64, 64]
    assert [lin.weight.shape[1] for lin in enc.levels[1].mlp.linears] == [131, 128, 128]
    assert [lin.weight.shape[1] for lin in enc.levels[2].mlp.linears] == [259, 256, 512]
    pts = torch.tensor(human_like_clouds(3, seed=5), dtype=torch.float32)
    out = enc(pts)
    assert out.shape == (3, 1024)
    out.square().mean().backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_pointnet_baseline_is_permutation_invariant():
    torch.manual_seed(0)
    enc = PointNetEncoder().eval()
    pts = torch.tensor(human_like_clouds(2, seed=6), dtype=torch.float32)
    perm = torch.randperm(512)
    with torch.no_grad():
        torch.testing.assert_close(enc(pts), enc(pts[:, perm]))
    assert enc(pts).shape == (2, 1024)


def _linear_case():
    g = torch.Generator().manual_seed(0)
    return torch.randn(300, 20, generator=g), torch.randn(40, 20, generator=g), torch.randn(40, generator=g)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16], ids=["float32", "bfloat16"])
@pytest.mark.parametrize("fused", [False, True], ids=["plain", "fused"])
def test_linear_act_matches_the_exact_product_and_keeps_autograd(monkeypatch, fused, dtype):
    if fused and not pn2.fused_linear_supported(dtype):
        pytest.skip(f"needs a CPU on which oneDNN runs a fused {str(dtype)[6:]} Linear (bfloat16: AVX-512 or "
                    f"AMX); oneDNN refused it on this one (torch CPU capability "
                    f"{torch.backends.cpu.get_cpu_capability()})")
    real, calls = pn2._FUSED_LINEAR, []

    def spy(x, *rest):
        calls.append(x.dtype)
        return real(x, *rest)

    if not fused:
        # What a CPU whose oneDNN refuses the op gets: the probe says no, so the op must
        # never be reached (this spy would still record it).
        monkeypatch.setattr(pn2, "fused_linear_supported", lambda d: False)
    monkeypatch.setattr(pn2, "_FUSED_LINEAR", spy)
    x, w, b = _linear_case()
    exact = x.double() @ w.double().t() + b.double()
    tol = dict(atol=1e-5, rtol=1e-5) if dtype == torch.float32 else dict(atol=0.1, rtol=0.05)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == torch.bfloat16):
        for relu, ref in ((True, exact.relu()), (False, exact)):
            out = pn2.linear_act(x, w, b, relu=relu)
            assert out.dtype == dtype
            torch.testing.assert_close(out.double(), ref, **tol)
    assert calls == ([dtype, dtype] if fused else [])
    w.requires_grad_()
    pn2.linear_act(x, w, b).sum().backward()
    assert len(calls) == (2 if fused else 0)   # the fused op has no backward
    torch.testing.assert_close(w.grad, (exact > 0).float().t() @ x)


@pytest.fixture
def fresh_probe():
    """Probe answers found with a fake op must not outlive the test."""
    pn2.fused_linear_supported.cache_clear()
    yield
    pn2.fused_linear_supported.cache_clear()


@pytest.mark.parametrize("behaviour", ["refuses", "ignores relu", "right"])
def test_fused_linear_probe_runs_once_and_keeps_only_a_working_op(monkeypatch, fresh_probe, behaviour):
    calls = []

    def fake(x, w, b, act, *rest):
        calls.append(act)
        if behaviour == "refuses":
            raise RuntimeError("could not create a primitive descriptor for the inner product "
                               "forward propagation primitive")
        y = F.linear(x.float(), w.float(), b.float())
        return (y.relu() if act == "relu" and behaviour == "right" else y).to(x.dtype)

    monkeypatch.setattr(pn2, "_FUSED_LINEAR", fake)
    assert pn2.fused_linear_supported(torch.bfloat16) is (behaviour == "right")
    probed = len(calls)
    x, w, b = _linear_case()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        outs = [pn2.linear_act(x, w, b) for _ in range(3)]
    # Cached: no second trial; a refused or wrong op is never called for real work.
    assert len(calls) == probed + (3 if behaviour == "right" else 0)
    assert all((o >= 0).all() for o in outs)


def test_grouping_statistics_count_copies_centres_and_padding_by_hand():
    rng = np.random.default_rng(3)
    # Short crops padded with copies of their own points, as the 512-point rule does.
    clouds = []
    for n_real in (5, 12, 30):
        real = rng.normal(0.0, 0.3, (n_real, 3)) + [0.5, 0.5, 0.5]
        clouds.append(real[np.concatenate([np.arange(n_real), rng.integers(0, n_real, 32 - n_real)])])
    pts = np.stack(clouds).astype(np.float32)
    levels = [{"npoint": 16, "radius": 0.3, "nsample": 8}, {"npoint": 4, "radius": 0.6, "nsample": 4}, {"mlp": [8]}]
    got = pn2.grouping_statistics(torch.from_numpy(pts), levels)
    assert len(got) == 2
    xyz = pts
    for stats, spec in zip(got, levels):
        keys = [[tuple(p) for p in c] for c in xyz]
        centre_idx = [_naive_fps(c, spec["npoint"]) for c in xyz]
        groups = [_naive_ball_query(c, c[ci], spec["radius"], spec["nsample"]) for c, ci in zip(xyz, centre_idx)]
        per_group = [len({k[j] for j in g}) for k, gs in zip(keys, groups) for g in gs]
        assert stats["distinct_input_points"] == pytest.approx(np.mean([len(set(k)) for k in keys]))
        assert stats["distinct_centres"] == pytest.approx(np.mean([len({k[j] for j in ci}) for k, ci in zip(keys, centre_idx)]))
        assert stats["distinct_per_group"] == pytest.approx(np.mean(per_group))
        assert stats["single_point_groups"] == pytest.approx(np.mean(np.array(per_group) == 1))
        assert stats["padded_slots"] == pytest.approx(1 - np.mean(per_group) / spec["nsample"])
        xyz = np.stack([c[ci] for c, ci in zip(xyz, centre_idx)])
    # The first crop has 5 distinct points: 16 centres can only be 5 distinct ones.
    assert got[0]["distinct_input_points"] == pytest.approx((5 + 12 + 30) / 3)
    assert got[0]["distinct_centres"] < 16
