"""Trainer (loss, densification, determinism, divergence) and the coarse_gs stage."""

import json

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F

from splatrl.config import deep_update, default_config
from splatrl.gs.model import GaussianModel
from splatrl.gs.train import GS_CURVE_COLUMNS, evaluate, ssim, train
from synthetic_gs import teacher_views
from splatrl.render.dataset import Views
from conftest import assert_figure

def _teacher_views() -> Views:
    return teacher_views(n_views=12, size=32, n_gaussians=80, seed=0)


CFG = dict(default_config()["gs"], iterations=120, init_points=300, densify_from=20, densify_until=100,
           densify_interval=20, opacity_reset_interval=1000, sh_degree_interval=40, log_interval=20, backend="cpu")


@pytest.fixture(scope="module")
def views():
    return _teacher_views()


@pytest.fixture(scope="module")
def trained(views):
    return train(views, CFG, seed=3, progress=False)


def test_training_fits_and_densifies(views, trained):
    model, curve = trained
    assert list(curve.columns) == list(GS_CURVE_COLUMNS) and len(curve) == 6
    assert curve["loss"].iloc[-1] < 0.6 * curve["loss"].iloc[0]
    assert model.num_gaussians > 300  # densification added Gaussians
    assert model.active_sh_degree == model.sh_degree == 3
    start = GaussianModel.from_points(*_init_like(views), sh_degree=3)
    assert evaluate(model, views).mean() > evaluate(start, views).mean() + 3


def _init_like(views):
    from splatrl.gs.train import backproject_depths

    pts, cols, dirs = backproject_depths(views, 300, np.random.default_rng(3))
    return pts, np.full_like(cols, 0.5), dirs


def test_training_is_deterministic(views, trained):
    cfg = dict(CFG, iterations=45)
    a, ca = train(views, cfg, seed=3, progress=False)
    b, cb = train(views, cfg, seed=3, progress=False)
    for (name, pa), (_, pb) in zip(a.named_parameters(), b.named_parameters()):
        assert torch.equal(pa, pb), name
    pd.testing.assert_series_equal(ca["loss"], cb["loss"])
    c, _ = train(views, cfg, seed=4, progress=False)
    assert not torch.equal(a.means, c.means)


def test_static_sh_mode_trains(views):
    model, curve = train(views, dict(CFG, iterations=40, appearance="sh"), seed=0, progress=False)
    assert model.appearance == "sh" and np.isfinite(curve["loss"]).all()


def test_divergence_stops_with_a_clear_error(views):
    bad = views.subset(np.arange(len(views)))
    bad.images[:] = np.nan
    with pytest.raises(FloatingPointError, match="iteration 1"):
        train(bad, dict(CFG, iterations=5), seed=0, progress=False)
    dark = views.subset(np.arange(len(views)))
    dark.eclipse[:] = True
    with pytest.raises(ValueError, match="lit"):
        train(dark, dict(CFG, iterations=5), seed=0, progress=False)


def test_ssim_matches_conv2d_definition():
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(20, 24, 3, generator=g), torch.rand(20, 24, 3, generator=g)
    assert ssim(x, x).item() == pytest.approx(1.0, abs=1e-5)
    t = torch.arange(11.0) - 5
    w1 = torch.exp(-t**2 / (2 * 1.5**2))
    w = (w1[:, None] * w1[None, :]) / w1.sum() ** 2
    w = w[None, None].repeat(3, 1, 1, 1)
    a, b = x.permute(2, 0, 1)[None], y.permute(2, 0, 1)[None]

    def blur(z):
        return F.conv2d(z, w, padding=5, groups=3)

    mx, my = blur(a), blur(b)
    sxx, syy, sxy = blur(a * a) - mx**2, blur(b * b) - my**2, blur(a * b) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    ref = (((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx**2 + my**2 + c1) * (sxx + syy + c2))).mean()
    assert ssim(x, y).item() == pytest.approx(ref.item(), abs=1e-5)


def test_coarse_gs_stage_writes_its_outputs(tmp_path):
    from plyfile import PlyData

    from splatrl.stages.coarse_gs import run as run_coarse_gs
    from splatrl.stages.dataset import run as run_dataset
    from splatrl.stages.target import run as run_target

    for d in ("t", "d", "gs"):
        (tmp_path / d).mkdir()
    base = default_config()
    run_target(base, {}, tmp_path / "t")
    dcfg = deep_update(base, {"dataset": {"n_sun_contexts": 6, "n_train": 24, "width": 32, "height": 32,
                                          "n_eval_per_context": 2, "withheld_fraction": 0.5}, "seed": 0})
    run_dataset(dcfg, {"target": tmp_path / "t"}, tmp_path / "d")
    gs = dict(CFG, iterations=30, init_points=500)
    run_coarse_gs({"gs": gs, "seed": 0}, {"dataset": tmp_path / "d", "target": tmp_path / "t"}, tmp_path / "gs")
    out = tmp_path / "gs"
    metrics = json.loads((out / "metrics.json").read_text())
    # the lit evaluation views (2 per lit Sun context), split by the withheld cone: the mean PSNR
    # of all of them is the views-weighted mean of the two groups', the pooled one lies between
    meta = json.loads((tmp_path / "d" / "meta.json").read_text())
    n_in, n_out = metrics["n_in_cone"], metrics["n_out_cone"]
    assert metrics["n_eval_lit"] == n_in + n_out == 2 * sum(not c["eclipse"] for c in meta["sun_contexts"])
    assert metrics["psnr_eval_lit"] == pytest.approx((n_in * metrics["psnr_in_cone"] + n_out * metrics["psnr_out_cone"])
                                                     / (n_in + n_out))  # fmt: skip
    pooled = sorted((metrics["psnr_pooled_in_cone"], metrics["psnr_pooled_out_cone"]))
    assert pooled[0] - 1e-9 <= metrics["psnr_pooled_eval_lit"] <= pooled[1] + 1e-9
    timings = json.loads((out / "timings.json").read_text())  # times live apart from the results
    assert {"train_time_s", "wall_time_s", "train_curve_elapsed_s"} <= set(timings)
    assert "elapsed_s" not in pd.read_csv(out / "train_curve.csv").columns
    assert metrics["iterations"] == 30 and metrics["n_in_cone"] > 0 and metrics["n_out_cone"] > 0
    assert 5 < metrics["psnr_pooled_eval_lit"] < 100
    assert GaussianModel.load(out / "model.pt").num_gaussians == metrics["n_gaussians"]
    assert PlyData.read(str(out / "point_cloud.ply"))["vertex"].count == metrics["n_gaussians"]
    assert len(pd.read_csv(out / "train_curve.csv")) == 2
    assert_figure(out / "depth_eval.png", pdf=False)
    with pytest.raises(ValueError, match="seed"):
        run_coarse_gs({"gs": gs, "seed": "zero"}, {"dataset": tmp_path / "d"}, tmp_path / "gs")


def test_densifier_schedule_boundaries_match_3dgs(monkeypatch):
    """3DGS densifies at from < it < until (every interval) and resets opacity at it < until (every
    reset interval): nothing happens at ``densify_until`` itself."""
    from splatrl.gs.config import GSConfig
    from splatrl.gs.train import Densifier, make_optimizer

    cfg = GSConfig.default(densify_from=2, densify_until=12, densify_interval=2, opacity_reset_interval=6)
    model = GaussianModel.from_points(np.random.default_rng(0).normal(size=(20, 3)), np.full((20, 3), 0.5),
                                      opacity=0.5)
    opt = make_optimizer(model, cfg, 1.0)
    dens = Densifier(cfg, 1.0, model.num_gaussians)
    densified, reset = [], []
    monkeypatch.setattr(Densifier, "_densify_and_prune", lambda self, m, o, it, g: densified.append(it))
    for it in range(1, 25):
        with torch.no_grad():
            model.opacity_logits.fill_(0.0)
        dens.step(model, opt, it, torch.Generator().manual_seed(0))
        if model.opacities.max() < 0.5:
            reset.append(it)
    assert densified == [4, 6, 8, 10] and reset == [6]


def test_init_views_and_extra_points_seed_the_initial_points_and_key_the_checkpoint(views, monkeypatch):
    """``train(..., init_views=)`` back-projects only those views' depth (a refinement whose
    captures carry no depth: ``refine.capture_points: none`` or ``sfm``) and ``extra_points`` are
    appended after the depth-sampled points (the draws of those unchanged); the training views stay
    all of them, and a checkpoint of another initialisation is not resumed."""
    import splatrl.gs.train as gt
    from splatrl.gs.config import GSConfig
    from splatrl.stages.refine import capture_points_mode

    first = views.subset(np.arange(len(views)) < 6)
    seen = []
    real = gt.initial_model
    monkeypatch.setattr(gt, "initial_model",
                        lambda v, cfg, rng, extra=None: (seen.append(len(v)), real(v, cfg, rng, extra))[1])
    cfg = dict(CFG, iterations=2)
    train(views, cfg, seed=3, progress=False)
    train(views, cfg, seed=3, progress=False, init_views=first)
    assert seen == [len(views), 6]
    g = GSConfig.from_dict(cfg)
    rng = np.random.default_rng(3)
    base, _ = real(first, g, np.random.default_rng(3))
    extra = (np.array([[0.1, 0.2, 0.3], [0.0, -0.1, 0.2]], np.float32), np.full((2, 3), 0.4, np.float32),
             np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], np.float32))  # fmt: skip
    more, _ = real(first, g, rng, extra)
    n = base.num_gaussians
    assert more.num_gaussians == n + 2
    assert torch.equal(more.means[:n], base.means) and torch.allclose(more.means[n:], torch.as_tensor(extra[0]))
    assert gt.gs_checkpoint_digest(views, g, 3) != gt.gs_checkpoint_digest(views, g, 3, init_views=first)
    assert (gt.gs_checkpoint_digest(views, g, 3, init_views=first)
            != gt.gs_checkpoint_digest(views, g, 3, init_views=first, extra_points=extra))  # fmt: skip
    assert capture_points_mode({"refine": {"capture_points": "sfm"}}) == "sfm"
    with pytest.raises(ValueError, match="capture_points"):
        capture_points_mode({"refine": {"capture_points": "captures"}})
    with pytest.raises(ValueError, match="gs.init"):
        real(first, GSConfig.from_dict(dict(cfg, init="random")), rng, extra)


def test_densifier_state_dict_round_trip():
    """state_dict holds every statistic the densifier keeps (CPU copies, not views of its tensors);
    load_state_dict restores them exactly, including a number of Gaussians other than its own."""
    from splatrl.gs.config import GSConfig
    from splatrl.gs.train import Densifier

    g = torch.Generator().manual_seed(0)
    src = Densifier(GSConfig.default(), 1.0, 7)
    for name in Densifier.STATE:
        setattr(src, name, torch.rand(7, generator=g))
    tensors = {k for k, v in vars(src).items() if torch.is_tensor(v)}
    assert tensors == set(Densifier.STATE) == {"grad_sum", "count", "max_radius"}
    state = src.state_dict()
    assert set(state) == set(Densifier.STATE)
    dst = Densifier(GSConfig.default(), 1.0, 3)
    dst.load_state_dict(state)
    for name in Densifier.STATE:
        assert torch.equal(getattr(dst, name), getattr(src, name)) and getattr(dst, name).device == dst.device
    src.grad_sum += 1.0  # the saved state is a copy
    dst.count += 1.0
    assert torch.equal(state["grad_sum"] + 1.0, src.grad_sum) and torch.equal(state["count"] + 1.0, dst.count)
