"""Checkpoints of the long stages: a GS training run and a PPO run interrupted after a checkpoint
and resumed end exactly (bit for bit, CPU, fixed seed) where an uninterrupted run ends; a
mismatching checkpoint is ignored; a real ``splatrl coarse_gs`` job killed with SIGKILL resumes
from its scratch folder on rerun, and the scratch folder goes once the job is complete."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import splatrl.gs.train as gs_train
import splatrl.rl.train as rl_train
from splatrl.core.checkpoint import load_checkpoint
from splatrl.config import default_config
from splatrl.gs.config import GSConfig
from splatrl.pipeline import SCRATCH_PREFIX, scratch_path
from splatrl.rl.config import PPOConfig
from tests.synthetic_gs import teacher_views


# the layout of a GS checkpoint file (TrainingState.save); a checkpoint of an earlier commit resumes
CHECKPOINT_KEYS = ["digest", "iteration", "active_sh_degree", "params", "optimizer", "densifier", "numpy_rng",
                   "torch_rng", "order", "rows", "acc", "elapsed_s"]


class _Interrupt(Exception):
    """Raised by a test hook to stop training right after a checkpoint (a simulated crash)."""


def _gs_cfg(**kw) -> GSConfig:
    base = dict(iterations=60, init_points=200, sh_degree_interval=20, densify_from=10, densify_until=50,
                densify_interval=10, opacity_reset_interval=30, log_interval=10, backend="cpu", threads=1,
                checkpoint_interval=0)
    return GSConfig.default(**{**base, **kw})


def _assert_same_model(a, b) -> None:
    pa, pb = dict(a.named_parameters()), dict(b.named_parameters())
    assert pa.keys() == pb.keys()
    for name in pa:
        assert pa[name].shape == pb[name].shape, name
        assert torch.equal(pa[name], pb[name]), f"{name}: max diff {float((pa[name] - pb[name]).abs().max())}"
    assert a.active_sh_degree == b.active_sh_degree


@pytest.fixture(scope="module")
def views():
    return teacher_views(8, 24, 40)


def test_gs_resumed_run_equals_uninterrupted(views, tmp_path, monkeypatch, capsys):
    """Crash at iteration 40 (after its checkpoint; densification and an opacity reset lie on both
    sides), rerun: the final parameters and the curve are bit-identical to a run without stops."""
    cfg = _gs_cfg()
    ref, ref_curve = gs_train.train(views, cfg, 3, progress=False)
    save = gs_train.save_checkpoint
    saved: list[int] = []

    def crash_after(path, state):
        save(path, state)
        saved.append(state["iteration"])
        if state["iteration"] == 40:
            raise _Interrupt

    monkeypatch.setattr(gs_train, "save_checkpoint", crash_after)
    with pytest.raises(_Interrupt):
        gs_train.train(views, cfg, 3, progress=False, checkpoint_dir=tmp_path, checkpoint_interval=20)
    assert saved == [20, 40] and (tmp_path / gs_train.CHECKPOINT_FILE).is_file()
    doc = load_checkpoint(tmp_path / gs_train.CHECKPOINT_FILE, gs_train.gs_checkpoint_digest(views, cfg, 3), "test")
    assert list(doc) == CHECKPOINT_KEYS and doc["iteration"] == 40 and set(doc["densifier"]) == set(gs_train.Densifier.STATE)
    monkeypatch.setattr(gs_train, "save_checkpoint", save)
    capsys.readouterr()
    model, curve = gs_train.train(views, cfg, 3, progress=False, checkpoint_dir=tmp_path, checkpoint_interval=20)
    assert "resumed from checkpoint" in capsys.readouterr().out
    assert list(curve["iteration"]) == list(ref_curve["iteration"]) and curve["iteration"].iloc[-1] == cfg.iterations
    _assert_same_model(ref, model)
    cols = [c for c in gs_train.GS_CURVE_COLUMNS if c != "elapsed_s"]
    assert curve[cols].equals(ref_curve[cols])


def test_gs_checkpoints_do_not_change_an_uninterrupted_run(views, tmp_path):
    """Writing checkpoints draws no random numbers: the run's result is the run without them."""
    cfg = _gs_cfg(iterations=30)
    ref, _ = gs_train.train(views, cfg, 5, progress=False)
    model, _ = gs_train.train(views, cfg, 5, progress=False, checkpoint_dir=tmp_path, checkpoint_interval=7)
    _assert_same_model(ref, model)


def test_gs_mismatching_checkpoint_is_ignored(views, tmp_path, capsys):
    """A checkpoint of another seed is not resumed (a note says so); the run starts over."""
    cfg = _gs_cfg(iterations=20)
    gs_train.train(views, cfg, 1, progress=False, checkpoint_dir=tmp_path, checkpoint_interval=10)
    capsys.readouterr()
    ref, _ = gs_train.train(views, cfg, 2, progress=False)
    model, _ = gs_train.train(views, cfg, 2, progress=False, checkpoint_dir=tmp_path, checkpoint_interval=10)
    out = capsys.readouterr().out
    assert "ignoring checkpoint" in out and "resumed" not in out
    _assert_same_model(ref, model)


@pytest.mark.slow
@pytest.mark.parametrize("implementation", ["numpy", "c"])
def test_ppo_resumed_run_equals_uninterrupted(implementation, tmp_path, monkeypatch, capsys):
    """PPO on the Splat-RL env (synthetic reward map) stopped after its checkpoint at 2048 of
    4096 timesteps and rerun: identical final weights (bit for bit) and training curve, on the
    numpy and the C arithmetic."""
    make_env = rl_train.make_env_factory(default_config(), "splatrl")
    cfg = PPOConfig.default(**{"total_timesteps": 4096, "n_envs": 2, "n_steps": 256, "batch_size": 256,
                               "n_epochs": 2, "checkpoint_interval": 1024, "implementation": implementation})
    ref, ref_curve, _ = rl_train.train_policy(make_env, cfg, 0, progress_bar=False)
    save = rl_train.PolicyCheckpoint._on_rollout_start
    saved: list[int] = []

    def crash_after(self):
        n_before = self.next_at
        save(self)
        if self.next_at != n_before:  # a checkpoint was written
            saved.append(self.model.num_timesteps)
            if self.model.num_timesteps >= 2048:
                raise _Interrupt

    monkeypatch.setattr(rl_train.PolicyCheckpoint, "_on_rollout_start", crash_after)
    with pytest.raises(_Interrupt):
        rl_train.train_policy(make_env, cfg, 0, progress_bar=False, checkpoint_dir=tmp_path)
    assert saved == [1024, 2048]
    monkeypatch.setattr(rl_train.PolicyCheckpoint, "_on_rollout_start", save)
    capsys.readouterr()
    model, curve, _ = rl_train.train_policy(make_env, cfg, 0, progress_bar=False, checkpoint_dir=tmp_path)
    out = capsys.readouterr().out
    assert "resumed from checkpoint" in out and "at timestep 2048 of 4096" in out
    assert model.num_timesteps == ref.num_timesteps == cfg.total_timesteps
    a, b = ref.policy.state_dict(), model.policy.state_dict()
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k}: max diff {float((a[k] - b[k]).abs().max())}"
    assert curve.drop(columns="wall_s").equals(ref_curve.drop(columns="wall_s"))
    # the checkpoint was written inside learn: the resumed optimizer still saves as SB3's
    assert model.policy.optimizer.state_dict()["param_groups"] == ref.policy.optimizer.state_dict()["param_groups"]


def test_ppo_mismatching_checkpoint_is_ignored(tmp_path, capsys):
    """A checkpoint of other PPO settings is not resumed."""
    make_env = rl_train.make_env_factory(default_config(), "splatrl")
    small = {"total_timesteps": 1024, "n_envs": 2, "n_steps": 128, "batch_size": 128, "n_epochs": 1,
             "checkpoint_interval": 256}
    rl_train.train_policy(make_env, PPOConfig.default(**small), 0, progress_bar=False, checkpoint_dir=tmp_path)
    assert (tmp_path / rl_train.CHECKPOINT_FILE).is_file()
    capsys.readouterr()
    rl_train.train_policy(make_env, PPOConfig.default(**{**small, "learning_rate": 1e-3}), 0, progress_bar=False,
                          checkpoint_dir=tmp_path)
    out = capsys.readouterr().out
    assert "ignoring checkpoint" in out and "resumed" not in out


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_killed_coarse_gs_job_resumes_from_its_scratch_folder(tmp_path, repo_root):
    """``splatrl coarse_gs`` (tiny config: 150 iterations, a checkpoint every 50) SIGKILLed once a
    checkpoint exists: the rerun says it resumed and from which iteration, completes, and leaves
    no scratch folder; the key is the same as without the kill (scratch is not in it). The kill
    waits on the checkpoint file (written atomically), not on a guessed duration."""
    from process_helpers import SAFETY_S, wait_until

    from splatrl.core.stagefiles import verify_stage_folder
    from splatrl.gs.model import GaussianModel

    results = tmp_path / "results"
    args = [sys.executable, "-m", "splatrl.cli", "coarse_gs", "--configfile", str(repo_root / "config" / "tiny.yaml"),
            "--results", str(results)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    subprocess.run([*args[:3], "dataset", *args[4:]], check=True, cwd=repo_root, env=env, capture_output=True,
                   timeout=SAFETY_S)
    proc = subprocess.Popen(args, cwd=repo_root, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: list((results / "coarse_gs").glob(f"{SCRATCH_PREFIX}*/{gs_train.CHECKPOINT_FILE}")),
                   "coarse_gs's first checkpoint", proc)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=SAFETY_S)
    assert proc.returncode == -signal.SIGKILL  # killed mid-training, not ended on its own
    scratch = next((results / "coarse_gs").glob(f"{SCRATCH_PREFIX}*"))
    done = subprocess.run(args, cwd=repo_root, env=env, capture_output=True, text=True, timeout=SAFETY_S)
    assert done.returncode == 0, done.stderr[-2000:]
    m = re.search(r"resumed from checkpoint .* at iteration (\d+) of 150", done.stdout + done.stderr)
    assert m and int(m.group(1)) % 50 == 0 and 50 <= int(m.group(1)) < 150, done.stdout[-2000:]
    out = Path(done.stdout.strip().splitlines()[-1])
    assert scratch_path(out) == scratch and not scratch.exists()
    assert verify_stage_folder(out)["stage"] == "coarse_gs"
    n = json.loads((out / "metrics.json").read_text())["n_gaussians"]
    assert GaussianModel.load(out / "model.pt").num_gaussians == n > 0
    assert not list((results / "coarse_gs").glob(".tmp-*"))
