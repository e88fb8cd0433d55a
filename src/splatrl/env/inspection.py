"""Orbital inspection sMDP (paper: "SMDP Formulation", "Orbital and Inspection Environment").

A chaser moves about a nadir-locked target on a circular orbit under HCW dynamics, in the target's
LVLH/body frame (x radial, y along-track, z orbit normal; m, s). Each decision is

    action a = [Δv_x, Δv_y, Δv_z, u_τ, u_cap] ∈ [-1, 1]^5                               (eq. 13)

    Δv = dv_max · a[0:3] / max(1, ‖a[0:3]‖)       (impulsive, LVLH, ‖Δv‖ ≤ 0.1 m/s)
    τ  = τ_min + (u_τ + 1)/2 · (τ_max − τ_min)     (coast, 10–300 s)
    capture requested when u_cap > capture_threshold.

Order within a step: a requested capture is evaluated at the current state s_t, **before** the
manoeuvre; then Δv is applied and the state coasts for τ. A capture succeeds when it is valid
(r_coll < ‖x‖ ≤ r_insp and the target not in eclipse, eq. 15) and novel (view direction
v = x/‖x‖ at least ``novelty_deg`` from every earlier successful capture). Successful captures
count against the budget (31); the step that uses the last one terminates the episode without
coasting. An episode also terminates when the chaser comes within r_coll (collision) or leaves
the keep-in sphere r_keepin (escape) during a coast, checked on samples every ``coast_check_dt_s``
and, for collision, on the chords between them (the state stops where it happened and
``info["tau"]`` is the coast time up to it); it is truncated once ``max_orbits`` orbital periods have elapsed.

Observation (float32), eq. (12), scaled to order one:

    [0:3]   position x / r_insp                       (inspection sphere = unit ball)
    [3:6]   velocity ẋ / (n r_insp)                   (n r_insp ≈ 0.28 m/s at 400 km)
    [6]     consumed budget fraction b = k / budget   in [0, 1]
    [7:9]   sin ν, cos ν of the target true anomaly
    [9:12]  body-frame unit Sun direction s(ν)
    [12]    I_valid at the current state (0/1)
    [13]    I_novel at the current state (0/1)
    [14:39] Splat-RL: SH coefficients ĉ(s) / √(4π) (so [14] is the sphere-mean predicted reward)
    [14:14+W] coverage: inspected flag (0/1) of each of the W = 100 waypoints

Rewards: Splat-RL r_t = I_cap I_valid I_novel r̂_GS(s_t, v_t) (eq. 14); coverage r_t = fraction of
waypoints newly inspected by a successful capture; both minus ``collision_penalty`` or
``escape_penalty`` on those terminations.

``info`` of every step: ``tau`` [s] (coast duration, for the sMDP discount γ_t = exp(-β τ_t)),
``delta_v`` [3] m/s (the impulse applied this step, LVLH),
``capture`` (None, or a dict of the attempted capture: position [3] m, view_dir [3], sun_dir [3],
true_anomaly rad, time_s, valid, novel, success, reward), ``delta_v_used`` [m/s] (Σ‖Δv‖ so far),
``n_captures``, ``time_s``, ``true_anomaly`` and ``event`` ("", "collision", "escape", "budget",
"time_limit").

Episode start: position uniform in the volume of the shell init_r_min ≤ ‖x‖ ≤ init_r_max; velocity
from ``init_velocity`` ("drift_free": [0, −2 n x0, 0], the no-drift HCW condition; "rest": 0) plus
isotropic Gaussian noise of ``init_velocity_sigma_mps`` per axis; true anomaly uniform in [0, 2π).
``reset(options={"state": [6], "true_anomaly": ν})`` fixes either (for tests and evaluation);
``options={"prior_views": [P,3]}`` adds earlier view directions (e.g. a previous rollout's
captures) that count for novelty but not against the budget; ``env.default_prior_views`` gives
every reset without that option the same ones, and ``env.default_start`` replaces the random
shell by one state (velocity noise added) and true anomaly.

Reward fields. The Splat-RL env reads its capture reward from any :class:`~splatrl.env.reward_map.RewardMap`
(``reward_map=``); which field it is is decided where the map is fitted, not here. The paper's PSNR
reward (eq. 10, ``psnr_grid.csv``), the geometric reward of splatrl-geo (``geo_grid.csv``) and
FisherRF's information gain (``fisher``: ``fisher_grid.csv`` of :mod:`splatrl.reward.fisher`,
10·log10 EIG mapped to [0, 1] as eq. 10 maps PSNR) are each a grid on the same lattice that the
reward stage fits with the same Sun-conditioned SH model into ``reward_model.npz``; load it with
:meth:`splatrl.reward.model.SunSHRewardMap.load` and pass it as ``reward_map``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from splatrl.env.config import CoverageConfig, EnvConfig, OrbitConfig
from splatrl.env.coverage import fibonacci_waypoints, inspected_by
from splatrl.env.reward_map import N_COEFFS, RewardMap, SyntheticRewardMap, image_reward
from splatrl.orbit.hcw import mean_motion, stm_basis, stm_modes
from splatrl.orbit.sun import eclipse_half_angle, sun_direction_body

OBS_BASE = 14  # position, velocity, budget, sin/cos ν, Sun, valid, novel
TWO_PI = 2.0 * math.pi
EVENTS = ("", "collision", "escape", "budget", "time_limit")
_TRUE1 = np.ones(1, dtype=bool)


def _config(cls, value):
    """The typed section ``value`` (an instance, its complete mapping, or None: the values of
    config/config.yaml, :meth:`splatrl.config.Section.default`)."""
    if value is None:
        return cls.default()
    if isinstance(value, Mapping):
        return cls.from_dict(value)
    if isinstance(value, cls):
        return value
    raise TypeError(f"expected {cls.__name__}, a mapping or None, got {type(value).__name__}")


class InspectionEnv(gym.Env):
    """Shared sMDP dynamics, capture logic and termination; subclasses supply the image reward.

    Subclass hooks: ``_extra_size`` (observation entries after index 14), ``_extra_bounds()``,
    ``_reset_extra()``, ``_write_extra(tail)`` (fill the float32 observation tail in place; the
    tail keeps its content between steps), ``_record_defaults`` (extra capture-record fields) and
    ``_image_reward(view [3], sun [3], record)`` -> float for a successful capture (may set them).

    The step works on Python floats and a few preallocated arrays because numpy's per-call
    overhead on 3- and 6-vectors, not arithmetic, bounds the throughput.
    """

    metadata = {"render_modes": []}
    _extra_size = 0
    _record_defaults: dict[str, Any] = {}  # env-specific capture-record fields, set on success

    def __init__(self, config: EnvConfig | Mapping | None = None, orbit: OrbitConfig | Mapping | None = None):
        super().__init__()
        self.cfg: EnvConfig = _config(EnvConfig, config)
        self.orbit_cfg: OrbitConfig = _config(OrbitConfig, orbit)
        self.default_prior_views: np.ndarray | None = None
        """[P, 3] view directions every reset without a ``prior_views`` option starts with (None:
        none), e.g. an iteration-2 policy trained in its deployment condition."""
        self.default_start: tuple[np.ndarray, float] | None = None
        """(state [6], true anomaly) every reset without a ``state`` option starts from instead of
        the random shell: the position as given, the velocity plus the env's Gaussian noise of
        ``init_velocity_sigma_mps`` per axis, the true anomaly as given unless the
        ``true_anomaly`` option is passed (None: the random start), e.g. an iteration-2 policy
        trained from where the first rollout ended."""
        cfg = self.cfg
        self.n = mean_motion(self.orbit_cfg.altitude_m)
        self.period_s = TWO_PI / self.n
        self.time_limit_s = cfg.max_orbits * self.period_s
        self._pos_scale = 1.0 / cfg.r_inspect_m
        self._vel_scale = 1.0 / (self.n * cfg.r_inspect_m)
        # Eclipse is an arc of half-width h in true anomaly about the anti-Sun point; cos(h) > 1 never hits.
        h = eclipse_half_angle(self.orbit_cfg.altitude_m, self.orbit_cfg.sun_elevation)
        self._ecl_centre = self.orbit_cfg.sun_longitude + math.pi
        self._cos_ecl_half = math.cos(h) if h > 0.0 else 2.0
        self._sun_lon = self.orbit_cfg.sun_longitude
        self._sun_cb = math.cos(self.orbit_cfg.sun_elevation)
        self._sun_sb = math.sin(self.orbit_cfg.sun_elevation)
        self._cos_novel = math.cos(math.radians(cfg.novelty_deg))
        self._r_coll2 = cfg.r_collision_m**2
        self._r_keep2 = cfg.r_keepin_m**2
        # Φ(t) x0 = [1, cos nt, sin nt, nt] · (B x0). Interior coast samples sit at fixed times
        # Δ, 2Δ, ... < τ, so their trig basis is computed once; only the end row changes per step.
        self._check_dt = cfg.coast_check_dt_s
        n_check = math.ceil(cfg.tau_max_s / self._check_dt) if self._check_dt > 0 else 0
        self._check_basis = stm_basis(self.n, self._check_dt * np.arange(1, n_check + 1)).reshape(n_check, 4)
        self._coast_basis = np.empty((n_check + 1, 4))
        self._modes_t = stm_modes(self.n).reshape(24, 6)  # rows j*6+i: (B_j)_i, so ._dot(x0) = [B_j x0]_j
        self._dirs = np.zeros((cfg.budget, 3))  # view directions of successful captures

        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        low = np.full(OBS_BASE + self._extra_size, -np.inf, dtype=np.float32)
        high = -low
        low[6:14], high[6:14] = -1.0, 1.0
        low[6], low[12:14] = 0.0, 0.0
        low[OBS_BASE:], high[OBS_BASE:] = self._extra_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_buf = np.zeros(OBS_BASE + self._extra_size, dtype=np.float32)

        self._prior = None  # [P,3] earlier view directions that count for novelty (reset option)
        self._state = [0.0] * 6  # Python floats: cheaper than a 6-array for per-step scalar math
        self._nu0 = 0.0
        self._t = 0.0
        self._k = 0
        self._dv_used = 0.0

    # -- subclass hooks -------------------------------------------------------------------------
    def _extra_bounds(self) -> tuple[float, float]:
        return -np.inf, np.inf

    def _reset_extra(self) -> None:
        pass

    def _write_extra(self, tail: np.ndarray) -> None:
        pass

    def _image_reward(self, view: np.ndarray, sun: np.ndarray, record: dict) -> float:
        raise NotImplementedError(f"{type(self).__name__} must define the image reward of a successful capture")

    # -- state helpers --------------------------------------------------------------------------
    @property
    def true_anomaly(self) -> float:
        """Current target true anomaly ν [rad] in [0, 2π)."""
        return (self._nu0 + self.n * self._t) % TWO_PI

    @property
    def time_s(self) -> float:
        """Time since the episode started [s]."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """Current chaser LVLH state [x, y, z, vx, vy, vz] (m, m/s), a copy."""
        return np.array(self._state)

    def _indicators(self) -> None:
        """Validity (eq. 15), novelty, view and Sun direction at the current state."""
        x, y, z = self._state[:3]
        r = math.sqrt(x * x + y * y + z * z)
        nu = self.true_anomaly
        self._nu = nu
        self._eclipse = math.cos(nu - self._ecl_centre) > self._cos_ecl_half
        self._valid = self.cfg.r_collision_m < r <= self.cfg.r_inspect_m and not self._eclipse
        self._view = np.array((x / r, y / r, z / r) if r > 0.0 else (1.0, 0.0, 0.0))
        k = self._k
        # Python max over ≤ 31 floats beats a numpy reduction call on arrays this small.
        self._novel = (k == 0 or max(self._dirs[:k].dot(self._view).tolist()) <= self._cos_novel) and (
            self._prior is None or float(self._prior.dot(self._view).max()) <= self._cos_novel)
        d = nu - self._sun_lon
        self._sun = (self._sun_cb * math.cos(d), -self._sun_cb * math.sin(d), self._sun_sb)

    def capture_conditions(self, positions, true_anomaly) -> dict[str, np.ndarray]:
        """The validity tests of eq. 15 at many states at once, as :meth:`step` applies them to a
        capture: ``in_range`` (r_coll < range ≤ r_insp) and ``eclipse`` (the true anomaly inside
        the eclipse arc), bool arrays over the rows of ``positions`` [N, 3] (LVLH, m) and
        ``true_anomaly`` [N] (rad). Novelty depends on the captures so far and is not included."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        nu = np.asarray(true_anomaly, dtype=float).reshape(-1)
        if len(nu) != len(pos):
            raise ValueError(f"capture_conditions: {len(pos)} positions but {len(nu)} true anomalies")
        r = np.linalg.norm(pos, axis=1)
        return {
            "in_range": (r > self.cfg.r_collision_m) & (r <= self.cfg.r_inspect_m),
            "eclipse": np.cos(nu - self._ecl_centre) > self._cos_ecl_half,
        }

    def _obs(self) -> np.ndarray:
        x, y, z, vx, vy, vz = self._state
        p, v = self._pos_scale, self._vel_scale
        buf = self._obs_buf
        buf[:OBS_BASE] = (
            x * p, y * p, z * p, vx * v, vy * v, vz * v, self._k / self.cfg.budget,
            math.sin(self._nu), math.cos(self._nu), *self._sun, self._valid, self._novel,
        )  # fmt: skip
        self._write_extra(buf[OBS_BASE:])
        return buf.copy()  # callers (vector envs, buffers) keep observations

    def _info(self, tau: float, record: dict | None, event: str, dv: np.ndarray) -> dict[str, Any]:
        return {
            "tau": tau,
            "delta_v": dv,
            "capture": record,
            "delta_v_used": self._dv_used,
            "n_captures": self._k,
            "time_s": self._t,
            "true_anomaly": self._nu,
            "event": event,
        }

    def _collision_time(self, start, traj, r2, tau: float) -> float:
        """Earliest time [s] in the coast at which the range reaches r_coll (inf if it does not).

        ``start`` is the position at the decision, ``traj`` the coast samples (at Δ, 2Δ, ... and τ,
        Δ = ``coast_check_dt_s``) and ``r2`` their squared ranges. Between samples (an arc of
        ≤ n Δ ≈ 2° of the orbit) the path is taken as the chord; range along a chord is convex, so
        the closest approach lies on one of the two chords beside the closest sample, and only
        those are solved for the entry into the sphere |p + u (q − p)| = r_coll.
        """
        i = r2.index(min(r2))
        last = len(traj) - 1
        dt = self._check_dt
        for j in (i - 1, i):  # chord from sample j (j = -1: the decision point) to sample j + 1
            if j + 1 > last:
                break
            p = start if j < 0 else traj[j]
            q = traj[j + 1]
            d0, d1, d2 = q[0] - p[0], q[1] - p[1], q[2] - p[2]
            dd = d0 * d0 + d1 * d1 + d2 * d2
            pd = p[0] * d0 + p[1] * d1 + p[2] * d2
            disc = pd * pd - dd * (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] - self._r_coll2)
            if dd == 0.0 or disc < 0.0:
                continue
            u = (-pd - math.sqrt(disc)) / dd  # first root: entering the sphere
            if 0.0 <= u <= 1.0:
                t0 = (j + 1) * dt
                t1 = tau if j + 1 == last else (j + 2) * dt
                return t0 + u * (t1 - t0)
        return math.inf

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"state", "true_anomaly", "prior_views"})
        if unknown:
            raise KeyError(f"unknown reset option(s) {unknown}; valid: ['prior_views', 'state', 'true_anomaly']")
        self._prior = None
        prior = options.get("prior_views", self.default_prior_views)
        if prior is not None:
            prior = np.asarray(prior, dtype=np.float64).reshape(-1, 3)
            norms = np.linalg.norm(prior, axis=1, keepdims=True)
            if not np.all(np.isfinite(prior)) or np.any(norms == 0):
                raise ValueError("reset option 'prior_views' must be finite non-zero [P, 3] directions")
            self._prior = prior / norms if len(prior) else None
        rng = self.np_random
        cfg = self.cfg
        if "state" in options:
            state = np.asarray(options["state"], dtype=np.float64)
            if state.shape != (6,) or not np.all(np.isfinite(state)):
                raise ValueError(f"reset option 'state' must be a finite [6] vector, got {options['state']!r}")
            r = float(np.linalg.norm(state[:3]))
            if not cfg.r_collision_m < r <= cfg.r_keepin_m:
                raise ValueError(
                    f"reset option 'state' has range {r} m, outside (r_collision_m, r_keepin_m] = "
                    f"({cfg.r_collision_m}, {cfg.r_keepin_m}]"
                )
        elif self.default_start is not None:
            start = np.asarray(self.default_start[0], dtype=np.float64)
            state = start + np.concatenate([np.zeros(3), rng.normal(scale=cfg.init_velocity_sigma_mps, size=3)])
        else:
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            lo, hi = cfg.init_r_min_m**3, cfg.init_r_max_m**3
            pos = direction * (lo + rng.random() * (hi - lo)) ** (1.0 / 3.0)  # uniform in volume
            vel = rng.normal(scale=cfg.init_velocity_sigma_mps, size=3)
            if cfg.init_velocity == "drift_free":
                vel[1] += -2.0 * self.n * pos[0]
            state = np.concatenate([pos, vel])
        if "true_anomaly" in options:
            nu0 = options["true_anomaly"]
        elif self.default_start is not None and "state" not in options:
            nu0 = float(self.default_start[1])
        else:
            nu0 = rng.random() * TWO_PI
        if not np.isfinite(nu0):
            raise ValueError(f"reset option 'true_anomaly' must be finite, got {nu0!r}")
        self._state = state.tolist()
        self._nu0 = float(nu0) % TWO_PI
        self._t = 0.0
        self._k = 0
        self._dv_used = 0.0
        self._reset_extra()
        self._indicators()
        return self._obs(), self._info(0.0, None, "", np.zeros(3))

    def step(self, action):
        if type(action) is np.ndarray and action.ndim == 1:
            a = action.tolist()
        else:
            a = np.ravel(np.asarray(action, dtype=np.float64)).tolist()
        if len(a) != 5 or not math.isfinite(sum(a)):  # a NaN or ±inf entry makes the sum non-finite
            raise ValueError(f"action must be a finite vector of 5 entries, got {action!r}")
        ax, ay, az, u_tau, u_cap = [1.0 if u > 1.0 else (-1.0 if u < -1.0 else float(u)) for u in a]
        cfg = self.cfg
        reward = 0.0
        record = None
        if u_cap > cfg.capture_threshold:
            success = self._valid and self._novel
            record = {
                "position": np.array(self._state[:3]),
                "view_dir": self._view.copy(),
                "sun_dir": np.array(self._sun),
                "true_anomaly": self._nu,
                "time_s": self._t,
                "valid": self._valid,
                "novel": self._novel,
                "success": success,
                "reward": 0.0,
                **self._record_defaults,
            }
            if success:
                record["reward"] = reward = float(self._image_reward(self._view, record["sun_dir"], record))
                self._dirs[self._k] = self._view
                self._k += 1
                if self._k >= cfg.budget:
                    # The last image ends the episode at the capture: no manoeuvre, no coast.
                    self._indicators()
                    return self._obs(), reward, True, False, self._info(0.0, record, "budget", np.zeros(3))

        # Impulse of norm ≤ dv_max, then coast for τ.
        scale = cfg.dv_max_mps / max(1.0, math.sqrt(ax * ax + ay * ay + az * az))
        dvx, dvy, dvz = ax * scale, ay * scale, az * scale
        self._dv_used += math.sqrt(dvx * dvx + dvy * dvy + dvz * dvz)
        x, y, z, vx, vy, vz = self._state
        kicked = np.array((x, y, z, vx + dvx, vy + dvy, vz + dvz))
        tau = cfg.tau_min_s + 0.5 * (u_tau + 1.0) * (cfg.tau_max_s - cfg.tau_min_s)
        m = max(0, math.ceil(tau / self._check_dt) - 1) if self._check_dt > 0 else 0  # interior samples < τ
        basis = self._coast_basis
        basis[:m] = self._check_basis[:m]
        nt = self.n * tau
        basis[m] = (1.0, math.cos(nt), math.sin(nt), nt)
        # [m+1][6] states along the coast (ndarray.dot: less call overhead than @ at this size)
        traj = basis[: m + 1].dot(self._modes_t.dot(kicked).reshape(4, 6)).tolist()
        r2 = [p[0] * p[0] + p[1] * p[1] + p[2] * p[2] for p in traj]  # Python beats numpy calls at this size
        t_event, event = math.inf, ""
        if max(r2) > self._r_keep2:
            j = next(j for j, q in enumerate(r2) if q > self._r_keep2)  # the first sample outside
            t_event, event = (tau if j == m else (j + 1) * self._check_dt), "escape"  # to within Δ
        t_hit = self._collision_time((x, y, z), traj, r2, tau)
        if t_hit <= t_event and t_hit < math.inf:
            t_event, event = t_hit, "collision"
        terminated = bool(event)
        if terminated:
            reward -= cfg.collision_penalty if event == "collision" else cfg.escape_penalty
            tau = t_event
            basis[0] = (1.0, math.cos(self.n * tau), math.sin(self.n * tau), self.n * tau)
            self._state = basis[0].dot(self._modes_t.dot(kicked).reshape(4, 6)).tolist()
        else:
            self._state = traj[m]
        self._t += tau
        truncated = not terminated and self._t >= self.time_limit_s
        if truncated:
            event = "time_limit"
        self._indicators()
        return self._obs(), reward, terminated, truncated, self._info(tau, record, event, np.array((dvx, dvy, dvz)))


class SplatRLInspectionEnv(InspectionEnv):
    """Splat-RL environment: image reward eq. (14) from a Sun-conditioned SH reward model.

    Args:
        config: :class:`EnvConfig`, a complete mapping (config section ``env``) or None for
            config/config.yaml's values (``EnvConfig.default(budget=3)`` changes some of them).
        orbit: :class:`OrbitConfig`, a complete mapping (section ``orbit``) or None (config/config.yaml's).
        reward_map: any :class:`RewardMap`; None builds :class:`SyntheticRewardMap`.

    Observation entries [14:39] hold ĉ(s(ν)) / √(4π), tabulated once over ν (``sun_table_size``
    points; the observation takes the nearest, ≤ 0.05° of true anomaly away by default) because the
    Sun, and so ĉ, depends on the true anomaly only.
    The capture reward itself calls ``reward_map.reward`` exactly.
    """

    _extra_size = N_COEFFS

    def __init__(
        self,
        config: EnvConfig | Mapping | None = None,
        orbit: OrbitConfig | Mapping | None = None,
        reward_map: RewardMap | None = None,
    ):
        self.reward_map = SyntheticRewardMap() if reward_map is None else reward_map
        if not isinstance(self.reward_map, RewardMap):
            raise TypeError(
                f"reward_map must provide reward(sun_dirs, view_dirs) and coefficients(sun_dirs), "
                f"got {type(self.reward_map).__name__}"
            )
        super().__init__(config, orbit)
        m = self.cfg.sun_table_size
        sun = sun_direction_body(np.arange(m) * (TWO_PI / m), self.orbit_cfg.sun_longitude, self.orbit_cfg.sun_elevation)
        coeffs = np.asarray(self.reward_map.coefficients(sun), dtype=np.float64)
        if coeffs.shape != (m, N_COEFFS) or not np.all(np.isfinite(coeffs)):
            raise ValueError(f"reward_map.coefficients must return finite [N, {N_COEFFS}], got {coeffs.shape}")
        self._coeff_table = (coeffs / math.sqrt(4.0 * math.pi)).astype(np.float32)
        self._table_step = m / TWO_PI

    def _write_extra(self, tail: np.ndarray) -> None:
        tail[:] = self._coeff_table[int(self._nu * self._table_step + 0.5) % self.cfg.sun_table_size]

    def _image_reward(self, view: np.ndarray, sun: np.ndarray, record: dict) -> float:
        # Called for successful captures only, i.e. where I_cap I_valid I_novel = 1 in eq. (14).
        r = float(image_reward(self.reward_map, _TRUE1, _TRUE1, _TRUE1, sun[None], view[None])[0])
        if not 0.0 <= r <= 1.0:
            raise ValueError(f"reward_map.reward returned {r!r}, outside [0, 1]")
        return r


class CoverageInspectionEnv(InspectionEnv):
    """Illumination-aware coverage baseline (Stephenson et al.; bsk_rl RSO inspection).

    A successful capture with view v and Sun s inspects every uninspected waypoint n̂ with
    n̂·v ≥ cos(view_angle) and n̂·s ≥ cos(sun_angle); the reward is the fraction of all
    waypoints newly inspected. Observation entries [14:14+W] are the inspected flags.

    Args:
        config, orbit: as for :class:`SplatRLInspectionEnv`.
        coverage: :class:`CoverageConfig`, a complete mapping (section ``coverage``) or None
            (config/config.yaml's).
        initial_inspected: bool [W] waypoints already inspected at every reset (e.g.
            :func:`splatrl.env.coverage.initial_coverage` of the coarse-GS training views); None: none.

    Capture records add ``waypoints_new`` (count newly inspected; 0 unless the capture succeeded).
    """

    _record_defaults = {"waypoints_new": 0}

    def __init__(
        self,
        config: EnvConfig | Mapping | None = None,
        orbit: OrbitConfig | Mapping | None = None,
        coverage: CoverageConfig | Mapping | None = None,
        initial_inspected: np.ndarray | None = None,
    ):
        self.coverage_cfg: CoverageConfig = _config(CoverageConfig, coverage)
        w = self.coverage_cfg.n_waypoints
        self._extra_size = w
        self.waypoints = fibonacci_waypoints(w)
        if initial_inspected is None:
            initial_inspected = np.zeros(w, dtype=bool)
        init = np.asarray(initial_inspected)
        if init.shape != (w,) or not (init.dtype == bool or np.isin(init, (0, 1)).all()):
            raise ValueError(f"initial_inspected must be bool [{w}] (n_waypoints), got shape {init.shape}, dtype {init.dtype}")
        self.initial_inspected = init.astype(bool)
        self.inspected = self.initial_inspected.copy()
        super().__init__(config, orbit)

    def _extra_bounds(self) -> tuple[float, float]:
        return 0.0, 1.0

    def _reset_extra(self) -> None:
        self.inspected = self.initial_inspected.copy()
        self._obs_buf[OBS_BASE:] = self.inspected

    # The flags change only at captures, so the observation tail is written there, not every step.

    def _image_reward(self, view: np.ndarray, sun: np.ndarray, record: dict) -> float:
        new = inspected_by(view[None], sun[None], self.waypoints, self.coverage_cfg)[0] & ~self.inspected
        self.inspected |= new
        self._obs_buf[OBS_BASE:] = self.inspected
        n_new = int(new.sum())
        record["waypoints_new"] = n_new
        return n_new / self.coverage_cfg.n_waypoints


ENV_KINDS = ("splatrl", "coverage")


def make_inspection_env(
    cfg: Mapping[str, Any],
    kind: str,
    reward_map: RewardMap | None = None,
    initial_inspected: np.ndarray | None = None,
) -> InspectionEnv:
    """Build the ``kind`` env ("splatrl" or "coverage") from a project config's ``orbit``, ``env``
    and (coverage) ``coverage`` sections. ``reward_map`` is for "splatrl" and
    ``initial_inspected`` (bool [n_waypoints]) for "coverage"; passing either to the other kind raises.
    """
    if kind == "splatrl":
        if initial_inspected is not None:
            raise ValueError("initial_inspected applies to the coverage env, not 'splatrl'")
        return SplatRLInspectionEnv(cfg["env"], cfg["orbit"], reward_map=reward_map)
    if kind == "coverage":
        if reward_map is not None:
            raise ValueError("reward_map applies to the Splat-RL env, not 'coverage'")
        return CoverageInspectionEnv(cfg["env"], cfg["orbit"], cfg["coverage"], initial_inspected)
    raise ValueError(f"env kind must be one of {ENV_KINDS}, got {kind!r}")
