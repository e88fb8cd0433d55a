"""Real SH basis (eq. 4): orthonormality by quadrature, closed forms, numpy/torch parity."""

import math

import numpy as np
import pytest
import torch

from splatrl.core.sh import n_basis, real_sh_basis, real_sh_basis_recurrence, sh_index


def _gauss_sphere(n_theta: int = 12, n_phi: int = 24):
    """Product quadrature on S²: Gauss–Legendre in cos θ, uniform in φ (exact to degree < 2·n_theta)."""
    mu, w_mu = np.polynomial.legendre.leggauss(n_theta)
    phi = 2 * np.pi * np.arange(n_phi) / n_phi
    mu_g, phi_g = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1 - mu_g**2)
    dirs = np.stack([s * np.cos(phi_g), s * np.sin(phi_g), mu_g], -1).reshape(-1, 3)
    weights = (w_mu[:, None] * np.full(n_phi, 2 * np.pi / n_phi)[None, :]).reshape(-1)
    return dirs, weights


@pytest.mark.parametrize("degree", [0, 1, 4, 6])
def test_orthonormal_by_quadrature(degree):
    dirs, w = _gauss_sphere()
    Y = real_sh_basis(dirs, degree)
    assert Y.shape == (len(dirs), n_basis(degree))
    gram = (Y * w[:, None]).T @ Y
    np.testing.assert_allclose(gram, np.eye(n_basis(degree)), atol=1e-12)


def test_low_order_closed_forms():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    Y = real_sh_basis(d, 2)
    pi = math.pi
    expected = {
        (0, 0): np.full_like(x, 0.5 * math.sqrt(1 / pi)),
        (1, -1): math.sqrt(3 / (4 * pi)) * y,
        (1, 0): math.sqrt(3 / (4 * pi)) * z,
        (1, 1): math.sqrt(3 / (4 * pi)) * x,
        (2, -2): 0.5 * math.sqrt(15 / pi) * x * y,
        (2, -1): 0.5 * math.sqrt(15 / pi) * y * z,
        (2, 0): 0.25 * math.sqrt(5 / pi) * (3 * z**2 - 1),
        (2, 1): 0.5 * math.sqrt(15 / pi) * x * z,
        (2, 2): 0.25 * math.sqrt(15 / pi) * (x**2 - y**2),
    }
    for (l, m), ref in expected.items():
        np.testing.assert_allclose(Y[:, sh_index(l, m)], ref, atol=1e-14, err_msg=f"Y_{l},{m}")


def test_degree4_zonal_and_sectoral():
    # Y_{4,0} = 3/16 sqrt(1/π) (35 z⁴ - 30 z² + 3); Y_{4,4} = 3/16 sqrt(35/π) (x⁴ - 6x²y² + y⁴).
    d = np.array([[0.3, -0.5, 0.8], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    Y = real_sh_basis(d, 4)
    np.testing.assert_allclose(Y[:, sh_index(4, 0)], 3 / 16 * math.sqrt(1 / math.pi) * (35 * z**4 - 30 * z**2 + 3))
    np.testing.assert_allclose(
        Y[:, sh_index(4, 4)], 3 / 16 * math.sqrt(35 / math.pi) * (x**4 - 6 * x**2 * y**2 + y**4), atol=1e-14
    )


@pytest.mark.parametrize("degree", range(9))
def test_monomial_form_matches_recurrence(degree):
    d = np.random.default_rng(degree).normal(size=(300, 3))
    np.testing.assert_allclose(real_sh_basis(d, degree), real_sh_basis_recurrence(d, degree), atol=1e-11)


def test_torch_matches_numpy_and_is_differentiable():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(4, 7, 3))
    Y_np = real_sh_basis(d, 4)
    t = torch.tensor(d, requires_grad=True)
    Y_t = real_sh_basis(t, 4)
    assert isinstance(Y_t, torch.Tensor) and Y_t.shape == (4, 7, 25) and Y_t.dtype == torch.float64
    np.testing.assert_allclose(Y_t.detach().numpy(), Y_np, atol=1e-14)
    # The basis of a normalised direction is invariant to its length: gradient ⟂ direction.
    (Y_t[..., sh_index(3, 1)].sum()).backward()
    radial = (t.grad * t.detach()).sum(-1)
    np.testing.assert_allclose(radial.numpy(), 0.0, atol=1e-12)
    assert torch.isfinite(real_sh_basis(torch.tensor([[0.0, 0.0, 2.0]], requires_grad=True), 4)).all()


def test_float32_kept_and_scale_invariant():
    d = np.array([[0.0, 3.0, 4.0]], dtype=np.float32)
    Y = real_sh_basis(d, 3)
    assert Y.dtype == np.float32
    np.testing.assert_allclose(Y, real_sh_basis(d / 5.0, 3), rtol=1e-6)


@pytest.mark.parametrize(
    "dirs,degree,match",
    [
        (np.zeros((2, 3)), 2, "zero-length"),
        (np.array([[np.nan, 0, 1.0]]), 2, "non-finite"),
        (np.ones((2, 2)), 2, r"\[\.\.\., 3\]"),
        (np.ones((2, 3)), -1, "degree"),
        (np.ones((2, 3)), 2.5, "degree"),
    ],
)
def test_bad_input_raises(dirs, degree, match):
    with pytest.raises(ValueError, match=match):
        real_sh_basis(dirs, degree)
