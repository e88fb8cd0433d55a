"""Forward-only renders of a trained Gaussian model for evaluation: the PSNR and geometric grids,
the meshes' depth views. The pixels, alphas and depths of :meth:`GaussianModel.render` bit for
bit, at a fraction of its cost.

:meth:`GaussianModel.render` is the training path: autograd functions, the parameters' activations
per call, the projection with the state a backward reuses, and every term of the Sun-conditioned
colour, all once per (camera, Sun) pair. An evaluation renders one fixed model at many pairs and
needs no gradient. :class:`Renderer`

* activates the parameters once (scales, opacities; for "sun" appearance sigmoid(albedo),
  sigmoid(specular) and the unit normals, csrc/infer.c ``gs_infer_sun_prepare``);
* projects and bins each camera once for all its Sun directions (the C kernels of
  :mod:`splatrl.gs.raster`, without the backward's state);
* evaluates the Sun visibility once per Sun direction (``gs_infer_sun_vis``) and a camera's
  view-dependent terms (view direction, SH residual, the normal turned to the camera) once for all
  its Sun directions (``gs_infer_sun_colors``);
* composites the colours of all Sun directions of a camera, and its depth, together: 16 channels
  per pass of the C compositor (``gs_forward``). Each channel is blended on its own with weights
  that do not depend on the colours, so a colour composited beside 15 others equals the one
  composited beside its depth alone (tests/test_gs_infer.py compares with ``torch.equal``).

So views are batched by camera, not by Sun: the Sun directions of one camera share its geometry,
its tile lists, its compositing weights and most of its colour terms, the views of one Sun share
only the visibility term. Models on other backends (gsplat, the torch reference) or on CUDA render
through :meth:`GaussianModel.render`, one pair at a time, with the same results as before.
"""

from __future__ import annotations

import numpy as np
import torch

from splatrl.gs import native
from splatrl.gs.raster import MAX_CHANNELS, composite_forward, depth_map, project_forward, rasterize

PASS_CHANNELS = MAX_CHANNELS + 1
"""Channels one pass of the C compositor blends (csrc/raster.c: :data:`~splatrl.gs.raster.MAX_CHANNELS`
colours and the depth)."""


class Camera:
    """One camera of a :class:`Renderer`: its viewmat, K and image size as the model's render
    takes them, and on the C path the projected Gaussians and their tile lists."""

    def __init__(self, renderer: "Renderer", viewmat, K, width: int, height: int):
        self.width, self.height = int(width), int(height)
        self.viewmat, self.K, self.center = renderer.model.camera_tensors(viewmat, K)
        if renderer.fast:
            r = renderer
            self.proj = project_forward(r.means, r.quats, r.scales, r.opacities, self.viewmat, self.K, self.width,
                                        self.height)  # fmt: skip
            self.depths = self.proj["depths"]


class Renderer:
    """Forward-only renders of ``model`` (a :class:`splatrl.gs.model.GaussianModel`, read once:
    later changes to it are not seen). The C path applies where :meth:`GaussianModel.render` would
    use the C backend (:attr:`fast`); elsewhere each call goes through the model's own render."""

    fast_path = True
    """False: every render goes through :meth:`GaussianModel.render` (per Sun) and
    :func:`~splatrl.gs.raster.rasterize` (per 15 channels), the path the tests compare with."""

    def __init__(self, model):
        self.model = model
        self.fast = Renderer.fast_path and model.render_backend == "cpu" and not model.means.is_cuda
        self._vis: dict = {}
        if not self.fast:
            return
        with torch.no_grad():
            self.means, self.quats, self.scales, self.opacities = (
                t.detach().float().contiguous() for t in (model.means, model.quats, model.scales, model.opacities))
            self.n = self.means.shape[0]
            self.sun = model.appearance == "sun"
            if self.sun:
                self.deg, self.exponent = int(model.active_sh_degree), float(model.specular_exponent)
                if not 0 <= self.deg <= 3 or (self.deg + 1) ** 2 - 1 > model.sh_rest.shape[1]:
                    raise ValueError(f"active SH degree {self.deg} needs 0..3 and {(self.deg + 1) ** 2 - 1} sh_rest rows")
                self.sh_rest, self.sun_vis = (t.detach().float().contiguous() for t in (model.sh_rest, model.sun_vis))
                normals, alb_l, spec_l = (t.detach().float().contiguous()
                                          for t in (model.normals, model.albedo_logits, model.specular_logits))
                self.n0, self.alb, self.ks = torch.empty(self.n, 3), torch.empty(self.n, 3), torch.empty(self.n)
                native.lib().gs_infer_sun_prepare(self.n, normals.data_ptr(), alb_l.data_ptr(), spec_l.data_ptr(),
                                                  self.n0.data_ptr(), self.alb.data_ptr(), self.ks.data_ptr(),
                                                  native.threads())

    def camera(self, viewmat, K, width: int, height: int) -> Camera:
        """The camera ``viewmat`` [4,4] (world→camera, OpenCV), ``K`` [3,3], ``width`` x ``height``
        px, projected and binned once for every render through it."""
        return Camera(self, viewmat, K, width, height)

    # ------------------------------------------------------------------ colours
    def _visibility(self, sun: torch.Tensor) -> torch.Tensor:
        """Sun visibility [N] of the unit Sun direction ``sun`` [3], remembered per direction."""
        key = sun.numpy().tobytes()
        vis = self._vis.get(key)
        if vis is None:
            if len(self._vis) >= 256:
                self._vis.clear()
            basis = self.model.sun_vis_basis(sun).float().contiguous()
            vis = self._vis[key] = torch.empty(self.n)
            native.lib().gs_infer_sun_vis(self.n, self.sun_vis.data_ptr(), self.sun_vis.shape[1], basis.data_ptr(),
                                          vis.data_ptr(), native.threads())
        return vis

    def _channels(self, cam: Camera, suns: list[torch.Tensor], depth: bool) -> list[torch.Tensor]:
        """The colours of the unit Sun directions ``suns`` at ``cam`` (sun j in channels 3j..3j+2)
        and with ``depth`` the camera depth after them (channel 3S), as compositing slabs: [N, 16]
        tensors of 16 consecutive channels (the last one narrower)."""
        n, S = self.n, len(suns)
        C = 3 * S + int(depth)
        buf = torch.empty(n * C)
        slabs = [buf[c0 * n:(c0 + w) * n].view(n, w) for c0 in range(0, C, PASS_CHANNELS)
                 for w in [min(PASS_CHANNELS, C - c0)]]
        if depth:
            slabs[-1][:, (C - 1) % PASS_CHANNELS] = cam.depths
        if not self.sun:  # "sh": colour = SH(view), no Sun (the model's own colours)
            col = self.model.colors(cam.center, suns[0]).detach().float()
            for j in range(S):
                for c in range(3):
                    k = 3 * j + c
                    slabs[k // PASS_CHANNELS][:, k % PASS_CHANNELS] = col[:, c]
            return slabs
        lit = [j for j, s in enumerate(suns) if float(s.norm()) != 0.0]  # eclipse: black, as GaussianModel.colors
        if lit:
            sl = torch.stack([suns[j] for j in lit]).float().contiguous()
            vis = torch.stack([self._visibility(suns[j]) for j in lit]).contiguous()
            L = len(lit)
            # straight into the slabs when every Sun is lit (a grid never renders eclipse)
            out, chans, slab = (buf, C, PASS_CHANNELS) if L == S else (torch.empty(n, 3 * L), 3 * L, 3 * L)
            center = cam.center.detach().float().contiguous()
            native.lib().gs_infer_sun_colors(n, L, self.means.data_ptr(), self.n0.data_ptr(), self.alb.data_ptr(),
                                             self.ks.data_ptr(), vis.data_ptr(), self.sh_rest.data_ptr(),
                                             self.sh_rest.shape[1], self.deg, center.data_ptr(), sl.data_ptr(),
                                             self.exponent, out.data_ptr(), chans, slab, native.threads())
        if len(lit) < S:
            for j in range(S):
                for c in range(3):
                    k = 3 * j + c
                    slabs[k // PASS_CHANNELS][:, k % PASS_CHANNELS] = out[:, 3 * lit.index(j) + c] if j in lit else 0.0
        return slabs

    # ------------------------------------------------------------------ compositing
    def _composite(self, cam: Camera, slabs: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(image [H,W,C], alpha [H,W,1]) of per-Gaussian channels given as slabs ([N, <= 16]
        contiguous tensors, C channels in all) at ``cam``: one pass of the C compositor per slab,
        with the camera's one projection and tile lists."""
        parts, T = [], None
        for col in slabs:
            img, t = composite_forward(cam.proj, self.opacities, col, cam.width, cam.height)
            parts.append(img)
            T = t if T is None else T  # every pass gives the same transmittance
        return (parts[0] if len(parts) == 1 else torch.cat(parts, -1)), (1.0 - T).unsqueeze(-1)

    def composite(self, cam: Camera, channels: torch.Tensor) -> dict:
        """Per-Gaussian ``channels`` [N,C] (any C >= 1) composited at ``cam``: dict ``image``
        [H,W,C], ``alpha`` [H,W,1] and the expected ``depth`` [H,W,1], as
        :func:`~splatrl.gs.raster.rasterize` gives them for ``channels`` as colours (on the other
        backends: rasterize per :data:`~splatrl.gs.raster.MAX_CHANNELS` channels)."""
        with torch.no_grad():
            if not self.fast:
                m = self.model
                args = (m.means.detach(), m.quats.detach(), m.scales.detach(), m.opacities.detach())
                parts = []
                for c0 in range(0, channels.shape[1], MAX_CHANNELS):
                    out = rasterize(*args, channels[:, c0:c0 + MAX_CHANNELS].contiguous(), cam.viewmat, cam.K,
                                    cam.width, cam.height, backend=m.render_backend)
                    parts.append(out["rgb"])
                return {"image": torch.cat(parts, -1), "alpha": out["alpha"], "depth": out["depth"]}
            C = channels.shape[1]
            chans = torch.cat([channels.float(), cam.depths[:, None]], -1)
            img, alpha = self._composite(cam, [chans[:, c0:c0 + PASS_CHANNELS].contiguous()
                                               for c0 in range(0, C + 1, PASS_CHANNELS)])
            return {"image": img[..., :C], "alpha": alpha, "depth": depth_map(img[..., C:], alpha)}

    # ------------------------------------------------------------------ renders
    def render_suns(self, cam: Camera, sun_dirs, depth: bool = False) -> dict:
        """The model at ``cam`` under each Sun direction of ``sun_dirs`` [S,3] (body frame; zero:
        eclipse). Returns dict ``rgb`` [S,H,W,3], ``alpha`` [H,W,1] and ``depth`` [H,W,1] (None
        without ``depth``): for each Sun what :meth:`GaussianModel.render` returns, bit for bit."""
        raw = np.asarray(sun_dirs, dtype=np.float64).reshape(-1, 3)
        with torch.no_grad():
            if not self.fast:
                outs = [self.model.render(cam.viewmat, cam.K, cam.width, cam.height, s, depth=depth) for s in raw]
                return {"rgb": torch.stack([o["rgb"] for o in outs]), "alpha": outs[-1]["alpha"],
                        "depth": outs[-1]["depth"]}
            suns = [self.model.sun_tensor(s) for s in raw]
            S = len(suns)
            img, alpha = self._composite(cam, self._channels(cam, suns, depth))
            rgb = img[..., : 3 * S].reshape(cam.height, cam.width, S, 3).permute(2, 0, 1, 3)
            return {"rgb": rgb, "alpha": alpha, "depth": depth_map(img[..., 3 * S:], alpha) if depth else None}

    def render(self, viewmat, K, width: int, height: int, sun_dir, depth: bool = True) -> dict:
        """One view, as :meth:`GaussianModel.render` (no background): dict ``rgb`` [H,W,3],
        ``alpha`` [H,W,1], ``depth`` [H,W,1] (None without ``depth``)."""
        out = self.render_suns(self.camera(viewmat, K, width, height), np.asarray(sun_dir, dtype=np.float64)[None], depth)
        return {**out, "rgb": out["rgb"][0]}


__all__ = ["Renderer", "Camera", "PASS_CHANNELS"]
