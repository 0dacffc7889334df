"""Losses and point-set distances against exact references.

Tolerances: every comparison below is float32 arithmetic against a float64
reference on the same float32 inputs; the largest differences measured were
3.9e-8 (emd vs permutation search), 2.4e-8 (emd vs scipy), 1.4e-8 (chamfer vs
brute force), 1.4e-8 (L_match vs the paper's sum) and exactly 0 (L_match of a
perfect indicator); the asserts allow 1e-5 (float32 rounding of sums of ~1e2
terms, with a wide margin) or 1e-6 where a single value is compared.
"""
import itertools

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from coalesce_lite import losses
from coalesce_lite.losses import ALPHA, chamfer, emd, match_loss, match_queries, mse_loss


def cloud(rng, *shape):
    return torch.as_tensor(rng.random(shape), dtype=torch.float32)


def unit_normals(rng, *shape):
    n = rng.normal(size=shape)
    return torch.as_tensor(n / np.linalg.norm(n, axis=-1, keepdims=True), dtype=torch.float32)


# ----------------------------------------------------------------------------- L_mse, L_match

def test_alpha_is_the_papers():
    assert ALPHA == 0.2 and losses.LAMBDA == 0.005


def test_mse_loss_value_and_integer_targets():
    rng = np.random.default_rng(0)
    pred = cloud(rng, 3, 50)
    target = torch.as_tensor(rng.random((3, 50)) > 0.5, dtype=torch.uint8)
    expected = np.mean((pred.numpy().astype(np.float64) - target.numpy()) ** 2)
    assert abs(mse_loss(pred, target).item() - expected) < 1e-6


def test_match_queries_offsets_points_along_unit_normals():
    rng = np.random.default_rng(1)
    p, n = cloud(rng, 2, 5, 3), unit_normals(rng, 2, 5, 3)
    q, t = match_queries(p, 3.0 * n, lam=0.01)          # normals are normalised first
    assert q.shape == (2, 10, 3) and t.shape == (2, 10)
    assert torch.allclose(q[:, :5], p + 0.01 * n, atol=1e-7)
    assert torch.allclose(q[:, 5:], p - 0.01 * n, atol=1e-7)
    assert t[:, :5].eq(0).all() and t[:, 5:].eq(1).all()


def test_match_loss_is_the_papers_formula():
    rng = np.random.default_rng(2)
    M = 64
    f_out, f_in = rng.random((1, M)), rng.random((1, M))        # f(p + lam n), f(p - lam n)
    paper = (np.sum(f_out ** 2) + np.sum((f_in - 1) ** 2)) / (2 * M)
    _, targets = match_queries(cloud(rng, 1, M, 3), unit_normals(rng, 1, M, 3))
    pred = torch.as_tensor(np.concatenate([f_out, f_in], axis=1), dtype=torch.float32)
    assert abs(match_loss(pred, targets).item() - paper) < 1e-6


def sphere_indicator(q, radius=0.3):
    return (torch.linalg.vector_norm(q, dim=-1) < radius).float()


def test_match_loss_is_zero_for_a_perfect_indicator_and_positive_otherwise():
    rng = np.random.default_rng(3)
    n = unit_normals(rng, 2, 1024, 3)
    p = 0.3 * n                                        # points on a sphere, outward normals
    q, t = match_queries(p, n)
    assert match_loss(sphere_indicator(q), t).item() == 0.0
    # a sphere 2 lambda too small misses the inner queries: f = 0 there, loss 1/2
    assert abs(match_loss(sphere_indicator(q, 0.3 - 0.01), t).item() - 0.5) < 1e-6


def test_match_loss_has_gradients_for_the_points_and_the_prediction():
    rng = np.random.default_rng(4)
    n = unit_normals(rng, 1, 100, 3)
    p = (0.31 * n).requires_grad_()                     # slightly off the sphere
    q, t = match_queries(p, n)
    pred = torch.sigmoid(50.0 * (0.3 - torch.linalg.vector_norm(q, dim=-1)))   # smooth indicator
    loss = match_loss(pred, t) + mse_loss(pred, t)
    loss.backward()
    assert torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0
    # moving the points inward (towards the surface) lowers the loss: the gradient points outward
    assert (p.grad * n).sum(-1).gt(0).all()


@pytest.mark.parametrize("call", [
    lambda: mse_loss(torch.zeros(2, 3), torch.zeros(2, 4)),
    lambda: mse_loss(torch.tensor([[float("nan")]]), torch.zeros(1, 1)),
    lambda: match_queries(torch.zeros(1, 4, 3), torch.zeros(1, 4, 3)),          # zero normals
    lambda: match_queries(torch.zeros(1, 4, 3), torch.ones(1, 5, 3)),
    lambda: match_queries(torch.zeros(1, 4, 2), torch.ones(1, 4, 2)),
    lambda: match_queries(torch.zeros(1, 4, 3), torch.ones(1, 4, 3), lam=0),
    lambda: match_queries(torch.zeros(1, 4, 3), torch.ones(1, 4, 3), lam="x"),
    lambda: match_loss(torch.zeros(1, 3), torch.zeros(1, 3)),                 # odd: not 2M
    lambda: emd(torch.zeros(1, 4, 3), torch.zeros(1, 5, 3)),
    lambda: emd(torch.zeros(4, 3), torch.zeros(4, 3)),
    lambda: emd(torch.zeros(1, 4, 3), torch.zeros(1, 4, 3), reduction="sum"),
    lambda: chamfer(torch.zeros(1, 4, 3), torch.zeros(2, 4, 3)),
    lambda: chamfer(torch.full((1, 2, 3), float("inf")), torch.zeros(1, 4, 3)),
    lambda: chamfer(torch.zeros(1, 0, 3), torch.zeros(1, 4, 3)),
])
def test_bad_input_raises_value_error(call):
    with pytest.raises(ValueError):
        call()


# ----------------------------------------------------------------------------- EMD

def brute_force_emd(a, b):
    """Mean Euclidean distance under the best of all N! matchings (float64)."""
    d = cdist(a, b)
    n = len(a)
    return min(d[np.arange(n), list(perm)].mean() for perm in itertools.permutations(range(n)))


@pytest.mark.parametrize("n", [1, 2, 5, 7])
def test_emd_matches_permutation_search(n):
    rng = np.random.default_rng(10 + n)
    a, b = cloud(rng, 3, n, 3), cloud(rng, 3, n, 3)
    got = emd(a, b, reduction="none")
    expected = [brute_force_emd(a[i].double().numpy(), b[i].double().numpy()) for i in range(3)]
    assert got.shape == (3,)
    assert np.allclose(got.numpy(), expected, atol=1e-5, rtol=0)
    assert abs(emd(a, b).item() - np.mean(expected)) < 1e-5


def test_emd_matches_scipy_on_random_sets():
    rng = np.random.default_rng(20)
    a, b = cloud(rng, 2, 300, 3), cloud(rng, 2, 300, 3) + 0.2
    for i, value in enumerate(emd(a, b, reduction="none").tolist()):
        d = cdist(a[i].double().numpy(), b[i].double().numpy())
        rows, cols = linear_sum_assignment(d)
        assert abs(value - d[rows, cols].mean()) < 1e-5


def test_emd_of_a_permuted_copy_is_zero_and_emd_is_symmetric():
    rng = np.random.default_rng(21)
    a, b = cloud(rng, 2, 64, 3), cloud(rng, 2, 64, 3)
    perm = torch.as_tensor(rng.permutation(64))
    assert emd(a, a[:, perm]).item() < 1e-6
    assert abs(emd(a, b).item() - emd(b, a).item()) < 1e-6
    # a pure translation by v: the identity matching costs |v|, and EMD <= |v|
    v = torch.tensor([0.3, 0.0, 0.4])
    assert emd(a, a + v).item() <= 0.5 + 1e-6


def test_emd_gradient_is_the_matched_unit_vector():
    rng = np.random.default_rng(22)
    a, b = cloud(rng, 1, 6, 3).double().requires_grad_(), cloud(rng, 1, 6, 3).double()
    assert torch.autograd.gradcheck(lambda x: emd(x, b), (a,))
    emd(a, b).backward()
    # each point moves along the unit vector away from its partner, scaled by 1/N
    assert np.allclose(torch.linalg.vector_norm(a.grad, dim=-1).numpy(), 1 / 6)


# ----------------------------------------------------------------------------- chamfer

def brute_force_chamfer(a, b):
    ab = np.mean([min(np.sum((x - y) ** 2) for y in b) for x in a])
    ba = np.mean([min(np.sum((x - y) ** 2) for x in a) for y in b])
    return ab + ba


def test_chamfer_matches_brute_force_with_unequal_sizes():
    rng = np.random.default_rng(30)
    a, b = cloud(rng, 3, 17, 3), cloud(rng, 3, 29, 3)
    got = chamfer(a, b, reduction="none")
    expected = [brute_force_chamfer(a[i].double().numpy(), b[i].double().numpy()) for i in range(3)]
    assert np.allclose(got.numpy(), expected, atol=1e-5, rtol=0)
    assert abs(chamfer(a, b).item() - np.mean(expected)) < 1e-5
    assert chamfer(a, a).item() == 0.0


def test_chamfer_in_chunks_equals_in_one_piece(monkeypatch):
    rng = np.random.default_rng(31)
    a, b = cloud(rng, 2, 100, 3), cloud(rng, 2, 70, 3)
    whole = chamfer(a, b, reduction="none")
    monkeypatch.setattr(losses, "_CHUNK", 2 * 70 * 7)      # 7 rows at a time, a ragged last chunk
    assert torch.equal(chamfer(a, b, reduction="none"), whole)


def test_chamfer_gradient():
    rng = np.random.default_rng(32)
    a, b = cloud(rng, 1, 8, 3).double().requires_grad_(), cloud(rng, 1, 5, 3).double()
    assert torch.autograd.gradcheck(lambda x: chamfer(x, b), (a,))


def test_numpy_inputs_are_accepted():
    rng = np.random.default_rng(33)
    a, b = rng.random((1, 10, 3)), rng.random((1, 10, 3))
    assert isinstance(chamfer(a, b), torch.Tensor) and isinstance(emd(a, b), torch.Tensor)
