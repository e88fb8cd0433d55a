"""Gymnasium inspection environments: the Splat-RL sMDP and the coverage baseline.

Importing this package registers ``splatrl/SplatRLInspection-v0`` (:class:`SplatRLInspectionEnv`)
and ``splatrl/CoverageInspection-v0`` (:class:`CoverageInspectionEnv`); both build with no
arguments, from config/config.yaml's values. The observation layout, action mapping and step order are documented in
:mod:`splatrl.env.inspection`.
"""

import gymnasium as gym

from splatrl.env.config import CoverageConfig, EnvConfig, OrbitConfig
from splatrl.env.coverage import fibonacci_waypoints, initial_coverage, initial_coverage_from_views, inspected_by
from splatrl.env.inspection import CoverageInspectionEnv, InspectionEnv, SplatRLInspectionEnv, make_inspection_env
from splatrl.env.reward_map import RewardMap, SyntheticRewardMap, image_reward
from splatrl.env.rollout import EpisodeResult, run_episode

SPLATRL_ENV_ID = "splatrl/SplatRLInspection-v0"
COVERAGE_ENV_ID = "splatrl/CoverageInspection-v0"

for _id, _entry in (
    (SPLATRL_ENV_ID, "splatrl.env.inspection:SplatRLInspectionEnv"),
    (COVERAGE_ENV_ID, "splatrl.env.inspection:CoverageInspectionEnv"),
):
    if _id not in gym.registry:  # importlib.reload must not re-register
        gym.register(id=_id, entry_point=_entry)

__all__ = [
    "COVERAGE_ENV_ID",
    "SPLATRL_ENV_ID",
    "CoverageConfig",
    "CoverageInspectionEnv",
    "EnvConfig",
    "EpisodeResult",
    "InspectionEnv",
    "OrbitConfig",
    "RewardMap",
    "SplatRLInspectionEnv",
    "SyntheticRewardMap",
    "fibonacci_waypoints",
    "image_reward",
    "initial_coverage",
    "initial_coverage_from_views",
    "inspected_by",
    "make_inspection_env",
    "run_episode",
]
