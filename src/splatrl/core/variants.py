"""Typed variants: what tells repeated jobs of one stage apart, one dataclass per stage.

The plan (:mod:`splatrl.pipeline.plan`) builds them from the rows of :mod:`splatrl.design`; a job's
config slice carries :meth:`as_dict` under ``variant`` (so the key) and its stage reads it back
with :meth:`from_cfg`, which checks every field: no stage reads a variant dict with silent
defaults. :meth:`as_dict` leaves out the fields at their defaults that earlier plans did not
write, so the same job has the same key.

This module imports nothing: a stage's source digest gains only this file.
"""

from __future__ import annotations

from dataclasses import dataclass

POLICY_KINDS = ("splatrl", "coverage")
"""Policy objectives: ``splatrl`` (a reward model's field) or ``coverage`` (the waypoint heuristic)."""
START_MODES = ("random", "continue")
"""Where a policy's training episodes start: the env's random shell, or where the ``previous``
rollout ended."""
CONTROL_RULES = ("random", "oracle", "fisher_greedy")
"""Selection rules of the ``control`` stage (:mod:`splatrl.rl.controls`)."""
PAPER_REWARD = "psnr"
"""The reward field of the paper's eq. (10): a variant without ``field`` / ``reward`` fits it."""


def _variant(cfg: dict, stage: str) -> dict:
    v = cfg.get("variant")
    if not isinstance(v, dict):
        raise ValueError(f"{stage}: the job's config has no variant (got {v!r}); plan it with splatrl.pipeline.plan")
    return v


def _check(stage: str, v: dict, allowed: tuple[str, ...]) -> None:
    extra = sorted(set(v) - set(allowed))
    if extra:
        raise ValueError(f"{stage}: unknown variant field(s) {extra}; known: {list(allowed)}")


def _choice(stage: str, name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{stage}: variant {name} must be one of {tuple(choices)}, got {value!r}")


@dataclass(frozen=True)
class RewardModelVariant:
    """A ``reward_model`` job: which grid of its input folder it fits."""

    field: str = PAPER_REWARD

    def as_dict(self) -> dict:
        return {} if self.field == PAPER_REWARD else {"field": self.field}

    @classmethod
    def from_cfg(cls, cfg: dict, fields) -> "RewardModelVariant":
        v = cfg.get("variant") or {}
        _check("reward_model", v, ("field",))
        out = cls(v.get("field", PAPER_REWARD))
        _choice("reward_model", "field", out.field, sorted(fields))
        return out


@dataclass(frozen=True)
class TrainPolicyVariant:
    """A ``train_policy`` job: the policy's objective, iteration, reward field and start."""

    kind: str
    iteration: int = 1
    reward: str = PAPER_REWARD
    """The reward model's field (Splat-RL; ignored by coverage)."""
    start: str = "random"

    def as_dict(self) -> dict:
        d: dict = {"kind": self.kind, "iteration": self.iteration}
        if self.kind == "splatrl" and self.reward != PAPER_REWARD:
            d["reward"] = self.reward
        if self.start != "random":
            d["start"] = self.start
        return d

    @property
    def title(self) -> str:
        """``splatrl``, ``splatrl (geometry reward)``: how the stage's outputs name the policy."""
        return self.kind + (f" ({self.reward} reward)" if self.kind == "splatrl" and self.reward != PAPER_REWARD else "")

    @classmethod
    def from_cfg(cls, cfg: dict) -> "TrainPolicyVariant":
        v = _variant(cfg, "train_policy")
        _check("train_policy", v, ("kind", "iteration", "reward", "start"))
        if "kind" not in v:
            raise ValueError("train_policy: the variant has no kind")
        out = cls(v["kind"], int(v.get("iteration", 1)), v.get("reward", PAPER_REWARD), v.get("start", "random"))
        _choice("train_policy", "kind", out.kind, POLICY_KINDS)
        _choice("train_policy", "start", out.start, START_MODES)
        return out


@dataclass(frozen=True)
class RolloutVariant:
    """A ``rollout`` job: the policy's objective, iteration and reward field (the episode continues
    from input ``previous`` when the iteration is above 1)."""

    kind: str
    iteration: int = 1
    reward: str = PAPER_REWARD

    def as_dict(self) -> dict:
        d: dict = {"kind": self.kind, "iteration": self.iteration}
        if self.kind == "splatrl" and self.reward != PAPER_REWARD:
            d["reward"] = self.reward
        return d

    @classmethod
    def from_cfg(cls, cfg: dict) -> "RolloutVariant":
        v = _variant(cfg, "rollout")
        _check("rollout", v, ("kind", "iteration", "reward"))
        if "kind" not in v:
            raise ValueError("rollout: the variant has no kind")
        out = cls(v["kind"], int(v.get("iteration", 1)), v.get("reward", PAPER_REWARD))
        _choice("rollout", "kind", out.kind, POLICY_KINDS)
        return out


@dataclass(frozen=True)
class ControlVariant:
    """A ``control`` job: its selection rule."""

    kind: str

    def as_dict(self) -> dict:
        return {"kind": self.kind}

    @classmethod
    def from_cfg(cls, cfg: dict) -> "ControlVariant":
        v = _variant(cfg, "control")
        _check("control", v, ("kind",))
        out = cls(v.get("kind"))
        _choice("control", "kind", out.kind, CONTROL_RULES)
        return out


@dataclass(frozen=True)
class RefineVariant:
    """A ``refine`` job: the model's name (``coverage-31``: :attr:`splatrl.design.Model.refine_name`)."""

    name: str

    def as_dict(self) -> dict:
        return {"name": self.name}

    @classmethod
    def from_cfg(cls, cfg: dict) -> "RefineVariant":
        v = _variant(cfg, "refine")
        _check("refine", v, ("name",))
        if not isinstance(v.get("name"), str):
            raise ValueError(f"refine: variant name must be a string, got {v.get('name')!r}")
        return cls(v["name"])
