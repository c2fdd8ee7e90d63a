"""interprior.geometry.sdf: trilinear grid lookup against analytic fields (hand-checkable values)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from interprior.geometry.sdf import SdfGrid, query_sdf, stack_grids


def _grid(fn, lo=-0.5, hi=0.5, n=65):
    xs = np.linspace(lo, hi, n)
    X, Y, Z = np.meshgrid(xs, xs, xs, indexing="ij")
    return SdfGrid(np.full(3, lo), np.full(3, xs[1] - xs[0]), fn(X, Y, Z).astype(np.float16))


def sphere(r=0.3):
    return lambda X, Y, Z: np.sqrt(X**2 + Y**2 + Z**2) - r


def test_linear_field_is_reproduced_exactly():
    # trilinear interpolation is exact for a linear function: d = x - 0.1 (a plane), gradient +x
    g = _grid(lambda X, Y, Z: X - 0.125, n=9)  # spacing 0.125: every value exact in float16
    p = torch.tensor([[0.2, 0.1, -0.3], [-0.05, 0.4, 0.0], [0.125, 0.0, 0.0]])
    d, v = query_sdf(g, p)
    assert torch.allclose(d, p[:, 0] - 0.125, atol=1e-6)
    expect = torch.zeros_like(p)
    expect[:, 0] = -(p[:, 0] - 0.125)  # to the plane x = 0.125
    assert torch.allclose(v, expect, atol=1e-6)


def test_sphere_distance_and_nearest_vector():
    r = 0.3
    g = _grid(sphere(r))
    h = float(g.spacing[0])
    p = torch.rand(5000, 3, generator=torch.Generator().manual_seed(0)) * 0.9 - 0.45
    d, v = query_sdf(g.to("cpu"), p)
    true = p.norm(dim=-1) - r
    assert (d - true).abs().max() < 0.15 * h  # smooth field: interpolation error << voxel
    on_surface = (p + v).norm(dim=-1)
    assert (on_surface - r).abs().max() < 0.3 * h
    radial = p / p.norm(dim=-1, keepdim=True)
    far = true.abs() > 0.02
    cos = -(v[far] * radial[far]).sum(-1) * torch.sign(true[far]) / v[far].norm(dim=-1)
    assert cos.min() > 0.99


def test_any_leading_shape_and_numpy_input():
    g = _grid(sphere())
    p = np.random.default_rng(1).uniform(-0.4, 0.4, (2, 5, 7, 3))
    d, v = query_sdf(g, p)
    assert d.shape == (2, 5, 7) and v.shape == (2, 5, 7, 3) and d.dtype == torch.float32
    d1 = query_sdf(g, torch.from_numpy(p.reshape(-1, 3)), return_vector=False)
    assert torch.allclose(d.reshape(-1), d1)


def test_outside_box_is_box_distance_plus_boundary_value():
    g = _grid(sphere(0.3))  # box [-0.5, 0.5]^3
    d, v = query_sdf(g, torch.tensor([[1.0, 0.0, 0.0]]))
    # clamped to (0.5, 0, 0) where the field is 0.2, plus 0.5 m outside: 0.7 (the exact value here)
    assert abs(float(d[0]) - 0.7) < 2e-3
    assert torch.allclose(v[0], torch.tensor([-0.7, 0.0, 0.0]), atol=5e-3)  # one-cell gradient, float16


def test_stacked_grids_match_individual_queries():
    a = _grid(sphere(0.3), n=33)
    b = _grid(lambda X, Y, Z: np.maximum.reduce([abs(X), abs(Y), abs(Z)]) - 0.2, lo=-0.4, hi=0.4, n=41)
    s = stack_grids([a, b])
    assert s.values.shape == (2, 41, 41, 41) and s.batched
    p = torch.rand(2, 300, 3) * 0.7 - 0.35
    d, v = query_sdf(s, p)  # leading dim = object
    for k, g in enumerate((a, b)):
        dk, vk = query_sdf(g, p[k])
        assert torch.allclose(d[k], dk, atol=1e-6) and torch.allclose(v[k], vk, atol=1e-6)
    idx = torch.tensor([1, 0, 1])
    d2 = query_sdf(s, p[0, :3], object_index=idx, return_vector=False)
    assert abs(float(d2[1]) - float(query_sdf(a, p[0, 1:2], return_vector=False)[0])) < 1e-6
    assert abs(float(d2[0]) - float(query_sdf(b, p[0, 0:1], return_vector=False)[0])) < 1e-6


def test_uniform_scaling_rule():
    g = _grid(sphere(0.3))
    p = torch.tensor([[0.1, 0.2, 0.05], [0.3, -0.2, 0.1]])
    d = query_sdf(g, p, return_vector=False)
    d2 = query_sdf(g.scaled(2.0), 2 * p, return_vector=False)
    assert torch.allclose(d2, 2 * d, atol=1e-5)


def test_bad_grids_are_rejected():
    with pytest.raises(ValueError, match="origin"):
        SdfGrid(np.zeros(2), np.ones(3), np.zeros((4, 4, 4), np.float16))
    with pytest.raises(ValueError, match="values"):
        SdfGrid(np.zeros(3), np.ones(3), np.zeros((4, 4), np.float16))
    with pytest.raises(ValueError, match="points"):
        query_sdf(_grid(sphere(), n=5), torch.zeros(4, 2))


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_gpu_matches_cpu():
    g = _grid(sphere())
    p = torch.rand(10000, 3) * 0.9 - 0.45
    d, v = query_sdf(g, p)
    dg, vg = query_sdf(g.to("cuda"), p.cuda())
    assert dg.device.type == "cuda"
    assert torch.allclose(dg.cpu(), d, atol=1e-5) and torch.allclose(vg.cpu(), v, atol=1e-4)


@pytest.mark.slow
def test_compiled_query_matches_eager():
    from interprior.geometry.sdf import compiled_query_sdf

    g = _grid(sphere()).to("cpu")
    p = torch.rand(4096, 3) * 0.9 - 0.45
    d, v = query_sdf(g, p)
    dc, vc = compiled_query_sdf()(g, p)
    assert torch.allclose(d, dc, atol=1e-5) and torch.allclose(v, vc, atol=1e-4)
