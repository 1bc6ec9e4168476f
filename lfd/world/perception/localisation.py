"""Localisation against the known map: a particle filter in the manner of AMCL, for many robots at once.

Each robot carries ``n_particles`` pose hypotheses (x, y, theta) with weights. Every command period
:meth:`ParticleFilter.predict` moves them by the odometry's (v, ω) held for the period, each particle with its own
draw of the odometry's noise (the sample motion model of Thrun, Burgard & Fox, *Probabilistic Robotics*, §5.4, on
velocities: the world's odometry noise is on v and ω); every scan :meth:`ParticleFilter.update` weighs them by the
likelihood field (§6.4): each of ``n_beams`` beams of the scan ends, seen from a particle, at some distance d from
the nearest wall or box of the map, and contributes ``z_hit exp(−d² / 2σ²) + z_rand / range_max`` (AMCL's
``likelihood_field`` model; readings at the range limits say nothing and are skipped). When the effective sample
size ``1 / Σ w²`` falls below ``resample_threshold`` of the particles, a robot's cloud is resampled (systematic
resampling, then a small roughening jitter). The estimate is the weighted mean (the circular mean of theta).

Arrays are (robots, particles, ...); every operation is elementwise or a reduction over one robot's particles,
and each robot draws from its own random stream, so a robot's estimate does not depend on the robots beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfd.metrics import clip
from lfd.world.maps import Map
from lfd.world.perception.field import LikelihoodField

__all__ = ["ParticleSettings", "ParticleFilter", "wrap"]


def wrap(angle):
    """Angles wrapped to (−π, π]."""
    return math.pi - np.remainder(math.pi - np.asarray(angle, float), 2.0 * math.pi)


@dataclass(frozen=True)
class ParticleSettings:
    """Settings of :class:`ParticleFilter`.

    Attributes
    ----------
    n_particles : int
        Pose hypotheses per robot.
    n_beams : int
        Beams of each scan the sensor model uses (evenly spaced over the rays; AMCL's ``max_beams``).
    sigma_hit : float
        [m] Spread of a beam's end around the nearest surface, on top of the depth noise (the map's cells, the
        scan's discreteness).
    z_hit, z_rand : float
        Weights of the hit and of the random reading (an unexplained point: a moving box, a blind spot).
    beam_weight : float
        Exponent of each beam's likelihood: neighbouring beams see the same surface and are not independent
        (AMCL's beam skipping and the tempered likelihoods of the literature); 1 treats them as independent.
    motion_noise : float
        The particles' v and ω spread, in multiples of the odometry's noise std (at least ``motion_floor``).
    motion_floor : tuple of float
        Least spread of v [m/s] and ω [rad/s] per period, so a noise-free odometry still explores.
    resample_threshold : float
        Resample a robot's cloud when its effective sample size is below this fraction of the particles.
    jitter : tuple of float
        Least and most std [m, rad] of the roughening added to resampled particles: (least position, least
        heading, most position, most heading). The most keeps a direction the scan cannot see (along a flat wall)
        from growing by the roughening at every resampling; the odometry's noise spreads it as it should.
    roughening : float
        The roughening's std is also at least this times the cloud's own std before resampling times the
        kernel bandwidth ``(4 / (N (d + 2)))^(1 / (d + 4))`` of a regularised particle filter (N particles, d = 3;
        Musso, Oudjane & Le Gland 2001): a cloud that collapsed onto a wrong pose early keeps the spread to move
        off it.
    init_spread : tuple of float
        Std [m, m, rad] of the initial cloud around the start pose.
    """

    n_particles: int = 200
    n_beams: int = 30
    sigma_hit: float = 0.05
    z_hit: float = 0.9
    z_rand: float = 0.1
    beam_weight: float = 0.5
    motion_noise: float = 1.5
    motion_floor: tuple[float, float] = (0.005, 0.005)
    resample_threshold: float = 0.5
    jitter: tuple[float, float, float, float] = (0.003, 0.003, 0.01, 0.01)
    roughening: float = 1.0
    init_spread: tuple[float, float, float] = (0.02, 0.02, 0.02)

    def __post_init__(self):
        for name in ("n_particles", "n_beams"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ParticleSettings.{name} must be a whole number >= 1, got {value!r}")
        if not (isinstance(self.roughening, (int, float)) and math.isfinite(self.roughening) and self.roughening >= 0):
            raise ValueError(f"ParticleSettings.roughening must be a number >= 0, got {self.roughening!r}")
        for name in ("sigma_hit", "beam_weight", "motion_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"ParticleSettings.{name} must be a positive number, got {value!r}")
        for name in ("z_hit", "z_rand", "resample_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ValueError(f"ParticleSettings.{name} must be in [0, 1], got {value!r}")
        if self.z_hit + self.z_rand <= 0:
            raise ValueError("ParticleSettings.z_hit + z_rand must be positive")
        for name, size in (("motion_floor", 2), ("jitter", 4), ("init_spread", 3)):
            value = tuple(getattr(self, name))
            if len(value) != size or not all(math.isfinite(float(x)) and float(x) >= 0 for x in value):
                raise ValueError(f"ParticleSettings.{name} must be {size} numbers >= 0, got {value!r}")
            object.__setattr__(self, name, tuple(float(x) for x in value))


class ParticleFilter:
    """AMCL-like localisation of n robots on one map (see the module docstring).

    Parameters
    ----------
    map : lfd.world.maps.Map
        The known map (walls and boxes; the moving box is not in it) and the sensor (range limits).
    settings : ParticleSettings, optional
    field : LikelihoodField, optional
        The map's likelihood field, when one is at hand (it costs ~0.1 s to build).
    """

    def __init__(self, map: Map, settings: ParticleSettings | None = None, field: LikelihoodField | None = None):
        self.map = map
        self.settings = ParticleSettings() if settings is None else settings
        self.field = LikelihoodField(map) if field is None else field
        self.n_robots = 0
        self._tables: dict[float, np.ndarray] = {}
        # the resampling's constants: particle steps, least and most roughening, kernel bandwidth
        self._jitter: tuple | None = None

    def reset(self, starts, seeds, *, odometry_noise=0.0, depth_noise=0.0, spread=None) -> None:
        """A cloud per robot around its start pose (n, 3) [m, m, rad], drawn from the robot's stream ``seeds``
        (n,); ``odometry_noise`` [m/s and rad/s] and ``depth_noise`` [m] (floats or (n,)) are the robots' sensor
        noise, ``spread`` (3,) the std of the initial cloud [m, m, rad] (default the settings')."""
        starts = np.asarray(starts, float).reshape(-1, 3)
        n, p = len(starts), self.settings.n_particles
        seeds = [int(s) for s in seeds]
        if len(seeds) != n:
            raise ValueError(f"{len(seeds)} seeds for {n} starts")
        self.n_robots = n
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self.odometry_noise = np.broadcast_to(np.asarray(odometry_noise, float), (n,)).copy()
        self.depth_noise = np.broadcast_to(np.asarray(depth_noise, float), (n,)).copy()
        spread = np.asarray(self.settings.init_spread if spread is None else spread, float)
        draws = np.stack([rng.standard_normal((p, 3)) for rng in self._rngs]) if n else np.empty((0, p, 3))
        self.particles = starts[:, None, :] + spread * draws
        self.particles[..., 2] = wrap(self.particles[..., 2])
        self.log_weights = np.zeros((n, p))
        self.resamples = np.zeros(n, dtype=int)
        rays = self.map.sensor.n_rays
        self._beams = np.unique(np.linspace(0, rays - 1, min(self.settings.n_beams, rays)).round().astype(int))

    # ------------------------------------------------------------------------------------------------ the filter
    def predict(self, robots, v, omega, dt: float) -> None:
        """Move the clouds of ``robots`` (m,) by odometry readings v [m/s], ω [rad/s] (m,) held for ``dt`` [s],
        each particle with its own draw of the readings' noise."""
        robots = np.asarray(robots, dtype=int)
        if len(robots) == 0:
            return
        cfg = self.settings
        p = cfg.n_particles
        draws = np.empty((len(robots), p, 2))
        for row, i in enumerate(robots.tolist()):
            self._rngs[i].standard_normal((p, 2), out=draws[row])
        sigma = cfg.motion_noise * self.odometry_noise[robots]
        v = np.asarray(v, float)[:, None] + np.maximum(sigma, cfg.motion_floor[0])[:, None] * draws[..., 0]
        w = np.asarray(omega, float)[:, None] + np.maximum(sigma, cfg.motion_floor[1])[:, None] * draws[..., 1]
        pts = self.particles[robots]
        # the exact arc of a held (v, ω), as the dead reckoning of lfd.policies.unicycle.unicycle_step
        th0 = pts[..., 2]
        th1 = th0 + w * dt
        c0, s0 = np.cos(th0), np.sin(th0)
        small = np.abs(w) < 1e-9
        if small.any():
            ws = np.where(small, 1.0, w)
            dx = np.where(small, v * dt * c0, v / ws * (np.sin(th1) - s0))
            dy = np.where(small, v * dt * s0, -v / ws * (np.cos(th1) - c0))
        else:  # (the arcs np.where would choose everywhere)
            dx = v / w * (np.sin(th1) - s0)
            dy = -v / w * (np.cos(th1) - c0)
        # the new poses written into the gathered rows, then back
        pts[..., 0] += dx
        pts[..., 1] += dy
        pts[..., 2] = wrap(th1)
        self.particles[robots] = pts

    def update(self, robots, ranges, angles) -> None:
        """Weigh the clouds of ``robots`` (m,) by their scans ``ranges`` (m, n_rays) [m] at ray ``angles``
        (n_rays,) [rad, robot frame], and resample those whose effective sample size dropped."""
        robots = np.asarray(robots, dtype=int)
        if len(robots) == 0:
            return
        cfg, sensor = self.settings, self.map.sensor
        beams = self._beams
        r = np.asarray(ranges, float)[:, beams]  # (m, B)
        a = np.asarray(angles, float)[beams]
        valid = (r > sensor.range_min + 1e-6) & (r < sensor.range_max - 1e-6)
        pts = self.particles[robots]  # (m, P, 3)
        # the beams' ends seen from every particle, (m, P, B): the ray directions turned by the particle's heading
        c, s = np.cos(pts[..., 2, None]), np.sin(pts[..., 2, None])
        rc, rs = r * np.cos(a), r * np.sin(a)  # (m, B) in the robot frame
        rc, rs = rc[:, None, :], rs[:, None, :]
        # x + c rc − s rs and y + s rc + c rs, in place (these arrays are the filter's largest)
        ex, ey, tmp = c * rc, s * rc, s * rs
        np.subtract(np.add(pts[..., 0, None], ex, out=ex), tmp, out=ex)
        np.add(np.add(pts[..., 1, None], ey, out=ey), np.multiply(c, rs, out=tmp), out=ey)
        cells = self.field.cells(ex, ey)
        loglik = np.empty(pts.shape[:2])
        # each robot's beam log-likelihood of every cell, tabulated once per depth noise (one or two values)
        noises = self.depth_noise[robots]
        if (noises == noises[0]).all():
            loglik[:] = np.where(valid[:, None, :], self._table(float(noises[0]))[cells], 0.0).sum(axis=2)
        else:
            for noise in np.unique(noises).tolist():
                rows = (noises == noise).nonzero()[0]
                loglik[rows] = np.where(valid[rows, None, :], self._table(noise)[cells[rows]], 0.0).sum(axis=2)
        loglik *= cfg.beam_weight
        logw = self.log_weights[robots] + loglik
        logw = logw - logw.max(axis=1, keepdims=True)
        self.log_weights[robots] = logw
        w = self.weights(robots)
        neff = 1.0 / (w * w).sum(axis=1)
        for row in (neff < cfg.resample_threshold * cfg.n_particles).nonzero()[0].tolist():
            self._resample(int(robots[row]), w[row])

    def _table(self, noise: float) -> np.ndarray:
        """log(z_hit exp(−d² / 2σ²) + z_rand / range_max) of every cell of the field (flat), σ² = σ_hit² +
        ``noise``²."""
        table = self._tables.get(noise)
        if table is None:
            cfg = self.settings
            d = self.field.grid.ravel()
            sigma2 = cfg.sigma_hit**2 + noise**2
            table = np.log(cfg.z_hit * np.exp(-0.5 * d * d / sigma2) + cfg.z_rand / self.map.sensor.range_max)
            self._tables[noise] = table
        return table

    def _resample(self, i: int, w: np.ndarray) -> None:
        """Systematic resampling of robot i's cloud (weights w (P,)), then the roughening jitter."""
        cfg, rng = self.settings, self._rngs[i]
        p = cfg.n_particles
        if self._jitter is None:
            floor = np.array([cfg.jitter[0], cfg.jitter[0], cfg.jitter[1]])
            ceiling = np.maximum(floor, np.array([cfg.jitter[2], cfg.jitter[2], cfg.jitter[3]]))
            self._jitter = (np.arange(p), floor, ceiling, (4.0 / (p * 5.0)) ** (1.0 / 7.0))
        steps, floor, ceiling, bandwidth = self._jitter
        positions = (rng.random() + steps) / p
        cum = np.cumsum(w)
        cum[-1] = 1.0
        idx = np.minimum(np.searchsorted(cum, positions), p - 1)
        old = self.particles[i]
        mean = np.sum(w[:, None] * old, axis=0)
        delta = old - mean
        delta[:, 2] = wrap(delta[:, 2])
        std = np.sqrt(np.sum(w[:, None] * delta * delta, axis=0))
        scale = clip(cfg.roughening * bandwidth * std, floor, ceiling)
        pts = old[idx] + rng.standard_normal((p, 3)) * scale
        pts[:, 2] = wrap(pts[:, 2])
        self.particles[i] = pts
        self.log_weights[i] = 0.0
        self.resamples[i] += 1

    # -------------------------------------------------------------------------------------------------- readouts
    def weights(self, robots) -> np.ndarray:
        """Normalised weights (m, P) of the clouds of ``robots``."""
        w = np.exp(self.log_weights[np.asarray(robots, dtype=int)])
        return np.divide(w, w.sum(axis=1, keepdims=True), out=w)

    def estimate(self, robots) -> np.ndarray:
        """Pose estimates (m, 3) of ``robots``: the weighted mean position and the circular mean heading."""
        robots = np.asarray(robots, dtype=int)
        w = self.weights(robots)
        pts = self.particles[robots]
        out = np.empty((len(robots), 3))
        out[:, 0] = (w * pts[..., 0]).sum(axis=1)
        out[:, 1] = (w * pts[..., 1]).sum(axis=1)
        np.arctan2((w * np.sin(pts[..., 2])).sum(axis=1), (w * np.cos(pts[..., 2])).sum(axis=1), out=out[:, 2])
        return out

    def spread(self, robots) -> np.ndarray:
        """Weighted std (m, 2) of the clouds' positions [m] (how sure each filter is)."""
        robots = np.asarray(robots, dtype=int)
        w = self.weights(robots)
        pts = self.particles[robots]
        est = self.estimate(robots)
        return np.column_stack([np.sqrt(np.sum(w * (pts[..., k] - est[:, k, None]) ** 2, axis=1)) for k in range(2)])
