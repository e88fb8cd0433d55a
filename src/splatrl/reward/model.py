"""Sun-conditioned spherical-harmonic reward model, eqs. (5)–(6).

An MLP f_θ maps the body-frame Sun direction s to SH coefficients c(s) = f_θ(s) [(L+1)²]; the
predicted reward of view direction v is r̂(s, v) = clip(y(v)ᵀ c(s), 0, 1) with y the real SH basis
of eq. (4). Training is in torch (full batch, AdamW, MSE); inference is a small numpy forward pass
because the RL environment queries it at every step.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import numpy as np
import torch
from scipy.special import expit

from splatrl.orbit import R_EARTH, orbit_radius
from splatrl.reward.config import RewardModelConfig
from splatrl.core.guards import check_finite
from splatrl.core.sh import n_basis, real_sh_basis

MODEL_FORMAT = "splatrl.reward.SunSHRewardMap/1"
REWARD_MAP_FILE = "reward_model.npz"  # the fitted map in a reward_model stage folder


@contextlib.contextmanager
def torch_single_threaded():
    """Run torch ops on one thread inside the block, then restore the previous count.

    The reward code's tensors are small (a few thousand rows): a second intra-op thread only adds
    synchronisation, and on a busy 2-core machine it made a 5000-Gaussian GS render 12x slower
    (177 vs 14 ms at 128x128, benchmarks/reward.py).
    """
    n_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield n_threads
    finally:
        torch.set_num_threads(n_threads)


def unit_directions(a, name: str) -> np.ndarray:
    """``a`` [..., 3] as float64 unit vectors; raises ValueError naming ``name`` on a bad shape or zero length."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"{name} must have shape [..., 3], got {a.shape}")
    n = np.sqrt(np.einsum("...i,...i->...", a, a))[..., None]
    if not np.all((n > 0) & (n < np.inf)):  # NaN fails both tests
        raise ValueError(f"{name} contains zero-length or non-finite directions")
    return a / n


def eclipse_sun_x(altitude_m: float) -> float:
    """Body-frame Sun x-component below which a circular orbit at ``altitude_m`` [m] is in eclipse.

    In the nadir-locked body frame the target sits at r·x̂ from Earth's centre, so the cylindrical
    shadow test of :func:`splatrl.orbit.in_eclipse` (r·ŝ < 0 and r²(1 - s_x²) < R_E²) reduces to
    s_x < -sqrt(1 - (R_E / r)²), whatever the Sun's elevation.
    """
    r = orbit_radius(altitude_m)
    if not r > R_EARTH:
        raise ValueError(f"altitude_m must be positive, got {altitude_m!r}")
    return -float(np.sqrt(1.0 - (R_EARTH / r) ** 2))


class SHRewardMap:
    """A reward over (Sun direction, view direction) given by SH coefficients that depend on the Sun.

    Subclasses define :meth:`_coefficients`; :meth:`coefficients` applies the optional eclipse
    gate and :meth:`reward` is eq. (6) for all of them, so the paper's model and the baselines of
    the fit report are scored the same way.

    ``eclipse_gate``: None, or the body-frame Sun x-component below which the target is in eclipse
    (:func:`eclipse_sun_x`). With a gate, Sun directions in eclipse get all-zero coefficients and so
    zero reward, the paper's eclipse rule, instead of asking the smooth model to learn the step.
    """

    degree: int
    eclipse_gate: float | None = None

    def _coefficients(self, sun_unit: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        """Ungated SH coefficients [..., (L+1)²] for unit Sun directions [..., 3]."""
        raise NotImplementedError

    def in_eclipse(self, sun_dirs) -> np.ndarray:
        """bool [...]: where the gate declares eclipse (all False without a gate)."""
        s = unit_directions(sun_dirs, "sun_dirs")
        if self.eclipse_gate is None:
            return np.zeros(s.shape[:-1], dtype=bool)
        return s[..., 0] < self.eclipse_gate

    def coefficients(self, sun_dirs) -> np.ndarray:
        """SH coefficients c(s) [..., (L+1)²] for body-frame Sun directions [..., 3] (zero in a gated eclipse)."""
        s = unit_directions(sun_dirs, "sun_dirs")
        c = self._coefficients(s)
        if self.eclipse_gate is not None:
            c = np.where((s[..., 0] < self.eclipse_gate)[..., None], 0.0, c)
        return c

    def reward(self, sun_dirs, view_dirs) -> np.ndarray:
        """Predicted reward r̂ [...] in [0, 1] (eq. 6) for Sun [..., 3] and view [..., 3] directions.

        Leading shapes broadcast; directions need not be unit length (they are normalised).
        """
        c = self.coefficients(sun_dirs)
        y = real_sh_basis(np.asarray(view_dirs, dtype=np.float64), self.degree)  # validates and normalises
        return np.clip(np.sum(y * c, axis=-1), 0.0, 1.0)


def training_samples(sun_dirs, view_dirs, rewards, eclipse_gate: float | None = None):
    """Checked training arrays: unit Sun [N,3], unit view [N,3], rewards [N] (float64).

    With an ``eclipse_gate`` the samples in eclipse are dropped: a gated field predicts them as
    exactly 0 whatever it is fit to. Raises ValueError on mismatched counts, non-finite rewards, or
    no sample left.
    """
    s = unit_directions(sun_dirs, "sun_dirs").reshape(-1, 3)
    v = unit_directions(view_dirs, "view_dirs").reshape(-1, 3)
    r = np.array(rewards, dtype=np.float64).reshape(-1)
    if not (len(s) == len(v) == len(r)) or len(r) == 0:
        raise ValueError(f"sample counts differ or are zero: sun {len(s)}, view {len(v)}, reward {len(r)}")
    if not np.all(np.isfinite(r)):
        raise ValueError("rewards contain non-finite values")
    if eclipse_gate is not None:
        lit = s[:, 0] >= eclipse_gate
        if not lit.any():
            raise ValueError(f"every training sample is in eclipse under the gate s_x < {eclipse_gate:.4f}")
        s, v, r = s[lit], v[lit], r[lit]
    return s, v, r


def build_coefficient_mlp(degree: int, hidden: int, layers: int) -> torch.nn.Sequential:
    """f_θ of eq. (5): 3 → hidden (× ``layers``, SiLU after each) → (degree+1)² linear outputs."""
    mods: list[torch.nn.Module] = []
    width_in = 3
    for _ in range(layers):
        mods += [torch.nn.Linear(width_in, hidden), torch.nn.SiLU()]
        width_in = hidden
    mods.append(torch.nn.Linear(width_in, n_basis(degree)))
    return torch.nn.Sequential(*mods)


def _silu(x: np.ndarray) -> np.ndarray:
    """SiLU x·σ(x); scipy's expit is one ufunc pass and does not overflow for large |x|."""
    return x * expit(x)


class SunSHRewardMap(SHRewardMap):
    """The paper's Sun-conditioned SH model with numpy inference.

    Holds the MLP as weight matrices ``weights[k]`` [out, in] and biases ``biases[k]`` [out]
    (float64); SiLU between layers, none after the last.
    """

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray], degree: int, eclipse_gate: float | None = None):
        if len(weights) != len(biases) or len(weights) < 1:
            raise ValueError(f"need equally many weights and biases (>= 1), got {len(weights)} and {len(biases)}")
        self.weights = [np.ascontiguousarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.ascontiguousarray(b, dtype=np.float64) for b in biases]
        self.degree = int(degree)
        self.eclipse_gate = None if eclipse_gate is None else float(eclipse_gate)
        if self.weights[0].shape[1] != 3:
            raise ValueError(f"first layer must take 3 inputs (Sun direction), has {self.weights[0].shape[1]}")
        if self.weights[-1].shape[0] != n_basis(self.degree):
            raise ValueError(
                f"last layer has {self.weights[-1].shape[0]} outputs, degree {self.degree} needs {n_basis(self.degree)}"
            )
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            if b.shape != (w.shape[0],) or (k > 0 and w.shape[1] != self.weights[k - 1].shape[0]):
                raise ValueError(f"layer {k}: weight {w.shape} and bias {b.shape} do not chain")
        # Transposed copies so the forward pass is x @ Wᵀ without a per-call transpose.
        self._wt = [np.ascontiguousarray(w.T) for w in self.weights]

    @classmethod
    def from_torch(cls, mlp: torch.nn.Sequential, degree: int, eclipse_gate: float | None = None) -> "SunSHRewardMap":
        """Copy the Linear layers of ``mlp`` (as built by :func:`build_coefficient_mlp`)."""
        lin = [m for m in mlp if isinstance(m, torch.nn.Linear)]
        return cls(
            [m.weight.detach().cpu().double().numpy() for m in lin],
            [m.bias.detach().cpu().double().numpy() for m in lin],
            degree,
            eclipse_gate,
        )

    def _coefficients(self, sun_unit: np.ndarray) -> np.ndarray:
        """c(s) = f_θ(s) of eq. (5)."""
        h = sun_unit
        last = len(self._wt) - 1
        for k, (wt, b) in enumerate(zip(self._wt, self.biases)):
            h = h @ wt + b
            if k < last:
                h = _silu(h)
        return h

    def save(self, path) -> None:
        """Write the model to ``path`` (numpy ``.npz``, no pickle)."""
        arrays = {"format": np.array(MODEL_FORMAT), "degree": np.array(self.degree)}
        # NaN encodes "no gate": npz holds arrays only.
        arrays["eclipse_gate"] = np.array(np.nan if self.eclipse_gate is None else self.eclipse_gate)
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"W{k}"], arrays[f"b{k}"] = w, b
        with open(path, "wb") as f:  # a file handle keeps numpy from appending ".npz"
            np.savez(f, **arrays)

    @classmethod
    def load(cls, path) -> "SunSHRewardMap":
        """Read a model written by :meth:`save`."""
        import zipfile

        from splatrl.core.stagefiles import StageFileError, stage_file_error

        path = Path(path)
        expected = f"a {MODEL_FORMAT} file (an .npz archive written by SunSHRewardMap.save)"
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:  # truncated or damaged archive
            raise stage_file_error(path, expected, e) from e
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise stage_file_error(path, expected, "not an .npz archive")
        with z:
            try:
                fmt = str(z["format"]) if "format" in z else None
                if fmt != MODEL_FORMAT:
                    raise stage_file_error(path, expected, f"format {fmt!r}")
                n = sum(1 for k in z.files if k.startswith("W"))
                gate = float(z["eclipse_gate"])
                bad = [k for k in z.files if k[0] in "Wb" and not np.isfinite(z[k]).all()]
                if bad:
                    raise stage_file_error(path, expected, f"non-finite weights in {bad}")
                return cls(
                    [z[f"W{k}"] for k in range(n)],
                    [z[f"b{k}"] for k in range(n)],
                    int(z["degree"]),
                    None if np.isnan(gate) else gate,
                )
            except StageFileError:
                raise
            except (OSError, KeyError, IndexError, ValueError, EOFError, zipfile.BadZipFile) as e:
                raise stage_file_error(path, expected, e) from e


def fit_sun_sh_reward_map(
    sun_dirs: np.ndarray,
    view_dirs: np.ndarray,
    rewards: np.ndarray,
    config: RewardModelConfig,
    seed: int = 0,
    val: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    n_history: int = 50,
    eclipse_gate: float | None = None,
) -> tuple[SunSHRewardMap, dict]:
    """Fit f_θ by full-batch AdamW on the MSE between y(v)ᵀ c(s) and the measured reward.

    Args:
        sun_dirs: [N,3] body-frame Sun directions of the training samples.
        view_dirs: [N,3] view directions of the training samples.
        rewards: [N] measured rewards (eq. 10) in [0, 1].
        config: architecture and optimiser (section ``reward_model``).
        seed: seeds the weight initialisation (the global torch RNG is left untouched).
        val: optional (sun_dirs, view_dirs, rewards) of held-out samples, scored in the history.
        n_history: number of evenly spaced epochs at which the history records the losses.
        eclipse_gate: None (the paper: fit every sample), or the Sun x-threshold of
            :func:`eclipse_sun_x`: samples in eclipse are then left out of the fit, since the gated
            model predicts them as exactly 0.

    Returns:
        (model, info): ``info`` has ``fit_s`` (wall seconds of the optimisation loop) and
        ``history``: a list of {epoch, train_mse, val_mse}, where train_mse is the optimised
        (unclipped) loss and val_mse the MSE of the clipped prediction r̂ (NaN without ``val``).

    The loss is taken on the unclipped y(v)ᵀ c(s): clipping inside the loss would zero the gradient
    of every sample predicted outside [0, 1], so such samples could never move back. The
    prediction r̂ clips, as in eq. (6).
    """
    train = _Batch.of(*training_samples(sun_dirs, view_dirs, rewards, eclipse_gate), config.degree, None)
    val_batch = None
    if val is not None:
        # Held-out samples keep their eclipse rows: the gated model must score them as 0.
        val_batch = _Batch.of(*training_samples(*val), config.degree, eclipse_gate)

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        mlp = build_coefficient_mlp(config.degree, config.hidden, config.layers)
    # fused: one kernel for all parameter updates; the per-epoch cost is dispatch overhead, not FLOPs.
    opt = torch.optim.AdamW(mlp.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)

    record_every = max(1, config.epochs // max(1, n_history))
    history = []
    with torch_single_threaded():  # 20×64 activations: a second thread only synchronises
        t0 = time.perf_counter()
        for epoch in range(1, config.epochs + 1):
            opt.zero_grad(set_to_none=True)
            loss = torch.mean((train.predict(mlp) - train.r) ** 2)
            if not torch.isfinite(loss):
                check_finite("reward-model fit loss (MSE)", loss, epoch, "fit_sun_sh_reward_map epoch")
            loss.backward()
            opt.step()
            if epoch % record_every == 0 or epoch == config.epochs:
                entry = {"epoch": epoch, "train_mse": float(loss.detach()), "val_mse": float("nan")}
                if val_batch is not None:
                    with torch.no_grad():
                        entry["val_mse"] = float(torch.mean((val_batch.predict(mlp, clip=True) - val_batch.r) ** 2))
                history.append(entry)
        fit_s = time.perf_counter() - t0
    return SunSHRewardMap.from_torch(mlp, config.degree, eclipse_gate), {"fit_s": fit_s, "history": history}


class _Batch:
    """Samples grouped by Sun direction for the torch fit.

    The grid has few distinct Sun directions (one per context), so the MLP runs on those only and
    its output is gathered per sample: exactly the full-batch loss and gradient at a fraction of
    the cost. ``dark`` [N] marks samples a gated model predicts as 0 (None: no gate).
    """

    def __init__(self, suns, index, basis, rewards, dark):
        self.suns, self.index, self.basis, self.r, self.dark = suns, index, basis, rewards, dark

    @classmethod
    def of(cls, s: np.ndarray, v: np.ndarray, r: np.ndarray, degree: int, eclipse_gate: float | None) -> "_Batch":
        s_unique, inverse = np.unique(s, axis=0, return_inverse=True)
        dark = None if eclipse_gate is None else torch.as_tensor(s[:, 0] < eclipse_gate)
        return cls(
            torch.as_tensor(s_unique, dtype=torch.float32),
            torch.as_tensor(inverse.reshape(-1), dtype=torch.long),
            torch.as_tensor(real_sh_basis(v, degree), dtype=torch.float32),
            torch.tensor(r, dtype=torch.float32),
            dark,
        )

    def predict(self, mlp: torch.nn.Module, clip: bool = False) -> torch.Tensor:
        """y(v)ᵀ c(s) per sample [N]; with ``clip``, r̂ of eq. (6) including the gate."""
        pred = (self.basis * mlp(self.suns)[self.index]).sum(-1)
        if not clip:
            return pred
        pred = pred.clamp(0.0, 1.0)
        return pred if self.dark is None else torch.where(self.dark, 0.0, pred)
