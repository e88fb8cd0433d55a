"""GaussianModel: Sun-conditioned appearance, files (.pt, standard 3DGS PLY), config."""

import numpy as np
import pytest
import torch

from splatrl.config import ConfigError
from splatrl.gs.config import GSConfig
from splatrl.gs.model import SH_C0, GaussianModel, view_sh_basis
from splatrl.render.camera import look_at


def _model(appearance="sun", n=60, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * 0.3
    m = GaussianModel.from_points(pts, rng.random((n, 3)), appearance=appearance, sh_degree=3, sun_vis_degree=2)
    with torch.no_grad():
        m.sh_rest.normal_(0, 0.05, generator=torch.Generator().manual_seed(seed))
        m.opacity_logits.fill_(1.0)
    return m


def test_view_sh_basis_uses_the_3dgs_convention():
    d = torch.tensor([[0.36, 0.48, 0.8]])
    b = view_sh_basis(d, 1)[0]
    c1 = 0.4886025119029199
    assert b.tolist() == pytest.approx([SH_C0, -c1 * 0.48, c1 * 0.8, -c1 * 0.36], rel=1e-5)


def test_sun_mode_follows_the_sun_and_is_black_in_eclipse():
    m = _model()
    vm, K = look_at([0.0, 0.0, 1.0], 5.0, 1.0, 32, 32)
    with torch.no_grad():
        m.normals.copy_(torch.tensor([0.0, 0.0, 1.0]).expand_as(m.normals))  # all face the camera
        m.sh_rest.zero_()
        lit = m.render(vm, K, 32, 32, np.array([0.0, 0.0, 1.0]))["rgb"]
        grazing = m.render(vm, K, 32, 32, np.array([1.0, 0.0, 0.0]))["rgb"]
        dark = m.render(vm, K, 32, 32, np.zeros(3))
    assert lit.max() > 0.2
    assert grazing.max() < 1e-3  # n·s = 0 and the specular lobe points away from the camera
    assert dark["rgb"].abs().max() == 0 and dark["alpha"].max() > 0.5  # eclipse: black, but still there
    # the Sun-visibility term can switch a Gaussian off for one Sun direction only
    with torch.no_grad():
        m.sun_vis[:, 2] = -50.0  # Y_1,0 ∝ z: dark when the Sun is along +z
        assert m.render(vm, K, 32, 32, np.array([0.0, 0.0, 1.0]))["rgb"].max() < 1e-3
        assert m.render(vm, K, 32, 32, np.array([0.0, 0.6, 0.8]) * -1)["rgb"].max() < 1e-3  # n·s < 0
        assert m.render(vm, K, 32, 32, np.array([0.0, 0.0, 1.0]) * -1)["rgb"].max() == 0


def test_render_accepts_numpy_and_torch_and_is_differentiable():
    m = _model("sh")
    vm, K = look_at([0.2, -1.0, 0.3], 5.0, 1.0, 24, 20)
    a = m.render(vm, K, 24, 20, [1.0, 0.0, 0.0])
    b = m.render(torch.as_tensor(vm), torch.as_tensor(K), 24, 20, torch.tensor([1.0, 0.0, 0.0]))
    assert a["rgb"].shape == (20, 24, 3) and a["alpha"].shape == (20, 24, 1) and a["depth"].shape == (20, 24, 1)
    assert torch.equal(a["rgb"], b["rgb"])
    a["rgb"].sum().backward()
    assert m.sh_dc.grad is not None and m.sh_dc.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="sun_dir"):
        m.render(vm, K, 24, 20, [1.0, 0.0])
    with pytest.raises(ValueError, match="viewmat"):
        m.render(vm[:3], K, 24, 20, [1.0, 0.0, 0.0])


@pytest.mark.parametrize("appearance", ["sun", "sh"])
def test_save_load_roundtrip(tmp_path, appearance):
    m = _model(appearance)
    m.save(tmp_path / "model.pt")
    m2 = GaussianModel.load(tmp_path / "model.pt")
    vm, K = look_at([0.5, 0.5, 0.7], 5.0, 1.0, 32, 32)
    with torch.no_grad():
        r1, r2 = m.render(vm, K, 32, 32, [0.6, 0.8, 0.0]), m2.render(vm, K, 32, 32, [0.6, 0.8, 0.0])
    assert m2.appearance == appearance and m2.num_gaussians == m.num_gaussians
    assert torch.equal(r1["rgb"], r2["rgb"]) and torch.equal(r1["depth"], r2["depth"])
    with pytest.raises(FileNotFoundError):
        GaussianModel.load(tmp_path / "missing.pt")


@pytest.mark.parametrize("appearance", ["sun", "sh"])
def test_ply_has_the_standard_3dgs_fields(tmp_path, appearance):
    from plyfile import PlyData

    m = _model(appearance)
    m.save_ply(tmp_path / "pc.ply")
    v = PlyData.read(str(tmp_path / "pc.ply"))["vertex"]
    names = set(v.data.dtype.names)
    standard = {"x", "y", "z", "nx", "ny", "nz", "opacity"} | {f"f_dc_{i}" for i in range(3)}
    standard |= {f"f_rest_{i}" for i in range(45)} | {f"scale_{i}" for i in range(3)} | {f"rot_{i}" for i in range(4)}
    assert standard <= names
    assert v.count == m.num_gaussians
    np.testing.assert_allclose(v["x"], m.means[:, 0].detach().numpy())
    np.testing.assert_allclose(v["scale_1"], m.log_scales[:, 1].detach().numpy())
    # f_rest is channel-major as in 3DGS: f_rest_{c*15+k}
    np.testing.assert_allclose(v["f_rest_16"], m.sh_rest[:, 1, 1].detach().numpy())


def test_model_rejects_wrong_parameters():
    m = _model("sh")
    params = {k: v.detach() for k, v in m.named_parameters()}
    with pytest.raises(ValueError, match="albedo_logits"):
        GaussianModel(params, appearance="sun")
    with pytest.raises(ValueError, match="appearance"):
        GaussianModel(params, appearance="pbr")
    with pytest.raises(ValueError, match="points"):
        GaussianModel.from_points(np.zeros((4, 2)), np.zeros((4, 3)))


def test_gsconfig_values_and_errors():
    cfg = GSConfig.default(iterations=10, appearance="sh")  # the rest: config/config.yaml's (3DGS values)
    assert cfg.iterations == 10 and cfg.ssim_lambda == 0.2 and cfg.densify_grad_threshold == 2e-4
    assert GSConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="gs.iteration"):
        GSConfig.from_dict({"iteration": 10})
    with pytest.raises(ConfigError, match="'gs.appearance': missing key"):
        GSConfig.from_dict({"iterations": 10})
    with pytest.raises(ConfigError, match="ssim_lambda"):
        GSConfig.default(ssim_lambda=1.5)
    with pytest.raises(ConfigError, match="appearance"):
        GSConfig.default(appearance="nerf")
