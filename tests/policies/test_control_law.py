"""The §4.4 closed form against numerical minimisation, and the unicycle mapping's limits."""

import numpy as np
import pytest
from scipy.optimize import minimize

from lfd import metrics
from lfd.policies import state_driven, time_driven, unicycle
from lfd.policies.base import Limits
from lfd.policies.state_driven import StateDrivenSettings as SDS
from lfd.policies.time_driven import TimeDrivenSettings as TDS


def random_spd(rng, d):
    a = rng.normal(size=(d, d))
    return a @ a.T + 0.1 * np.eye(d)


def random_problem(rng):
    x_t = rng.uniform(0, 6, size=2)
    goal = rng.uniform(0, 6, size=2)
    n = rng.normal(size=2)
    return dict(
        x_t=x_t,
        horizon=rng.uniform(0.05, 1.5),
        goal=goal,
        position=(rng.uniform(0, 6, 2), random_spd(rng, 2)),
        velocity=(rng.normal(size=2), random_spd(rng, 2)),
        goal_delta=(rng.normal(size=2), random_spd(rng, 2)),
        obstacle=(rng.uniform(0.2, 2), n / np.linalg.norm(n), rng.uniform(0.2, 2), rng.uniform(0.01, 1)),
    )


@pytest.mark.parametrize("seed", range(8))
def test_closed_form_equals_constrained_numerical_optimum(seed):
    """Minimise H over the variables ξ_i and x jointly, with the constraints ξ_i = J_i x + c_i imposed as
    equality constraints (SLSQP): the paper's Lagrangian problem solved without the closed form."""
    rng = np.random.default_rng(seed)
    prob = random_problem(rng)
    terms = unicycle.imitation_terms(
        prob["x_t"],
        prob["horizon"],
        position=prob["position"],
        velocity=prob["velocity"],
        goal_delta=prob["goal_delta"],
        goal=prob["goal"],
        obstacle=prob["obstacle"],
    )
    x_star, A = unicycle.fuse(terms)
    dims = [len(t.target) for t in terms]
    splits = np.cumsum(dims)[:-1]

    def unpack(z):
        return np.split(z[:-2], splits), z[-2:]

    def H(z):
        xis, _ = unpack(z)
        return sum(float((t.target - xi) @ t.precision @ (t.target - xi)) for t, xi in zip(terms, xis))

    def constraints(z):
        xis, x = unpack(z)
        return np.concatenate([xi - (t.jacobian @ x + t.offset) for t, xi in zip(terms, xis)])

    z0 = np.concatenate([t.target for t in terms] + [prob["x_t"]])
    res = minimize(
        H, z0, method="SLSQP", constraints={"type": "eq", "fun": constraints}, options={"ftol": 1e-14, "maxiter": 500}
    )
    assert res.success, res.message
    _, x_num = unpack(res.x)
    np.testing.assert_allclose(x_star, x_num, atol=1e-5 * (1 + np.abs(x_star).max()))
    assert unicycle.imitation_cost(x_star, terms) <= res.fun + 1e-8
    # A is the Hessian/2 of H(x): H(x* + δ) − H(x*) = δᵀAδ for any δ.
    delta = rng.normal(size=2)
    assert unicycle.imitation_cost(x_star + delta, terms) - unicycle.imitation_cost(x_star, terms) == pytest.approx(
        delta @ A @ delta, rel=1e-8
    )


def test_fusion_limits():
    """One term gives its own target; an overwhelming precision wins; equal precisions average."""
    x_t = np.array([1.0, 1.0])
    tiny, huge = 1e-6 * np.eye(2), 1e6 * np.eye(2)
    terms = unicycle.imitation_terms(x_t, 0.5, position=([2.0, 3.0], np.eye(2)))
    np.testing.assert_allclose(unicycle.fuse(terms)[0], [2.0, 3.0])
    terms = unicycle.imitation_terms(x_t, 0.5, position=([2.0, 3.0], huge), velocity=([0.4, 0.0], tiny))
    np.testing.assert_allclose(unicycle.fuse(terms)[0], x_t + 0.5 * np.array([0.4, 0.0]), atol=1e-6)
    goal = np.array([5.0, 3.0])
    terms = unicycle.imitation_terms(
        x_t, 0.5, position=([2.0, 2.0], np.eye(2)), goal_delta=([3.0, 3.0], np.eye(2)), goal=goal
    )
    np.testing.assert_allclose(unicycle.fuse(terms)[0], ([2.0, 2.0] + (goal - [3.0, 3.0])) / 2)
    with pytest.raises(ValueError, match="at least one term"):
        unicycle.fuse([])


def test_unicycle_respects_limits_and_turns_toward_target():
    rng = np.random.default_rng(3)
    u = rng.normal(scale=2.0, size=(500, 2))
    theta = rng.uniform(-np.pi, np.pi, 500)
    v, w = unicycle.unicycle_command(u, theta, v_max=0.7, omega_max=np.pi)
    assert np.all((v >= 0) & (v <= 0.7)) and np.all(np.abs(w) <= np.pi)
    err = metrics.wrap_angle(np.arctan2(u[:, 1], u[:, 0]) - theta)
    assert np.all(np.sign(w[np.abs(err) > 1e-6]) == np.sign(err[np.abs(err) > 1e-6]))
    assert np.all(v[np.abs(err) > np.pi / 2] == 0)  # facing away: turn in place first
    # Aligned with the heading: v is the (clipped) speed, no turning.
    assert unicycle.unicycle_command([0.3, 0.0], 0.0, v_max=0.7, omega_max=np.pi) == pytest.approx((0.3, 0.0))
    assert unicycle.unicycle_command([0.0, 2.0], np.pi / 2, v_max=0.7, omega_max=np.pi) == pytest.approx((0.7, 0.0))
    assert unicycle.unicycle_command([0.0, 0.0], 1.0, v_max=0.7, omega_max=np.pi) == (0.0, 0.0)


def test_integrate_unicycle_matches_fine_euler():
    rng = np.random.default_rng(4)
    v, w = rng.uniform(0, 0.7, 40), rng.uniform(-2, 2, 40)
    w[::5] = 0.0
    poses = unicycle.integrate_unicycle(np.array([1.0, 2.0, 0.3]), v, w, 0.05)
    sub = 2000
    p = np.array([1.0, 2.0, 0.3])
    for vk, wk in zip(v, w):
        for _ in range(sub):
            p = p + 0.05 / sub * np.array([vk * np.cos(p[2]), vk * np.sin(p[2]), wk])
    np.testing.assert_allclose(poses[-1, :2], p[:2], atol=1e-4)
    assert metrics.wrap_angle(poses[-1, 2] - p[2]) == pytest.approx(0.0, abs=1e-6)


def test_batched_fusion_equals_fuse():
    """The control loop's fusion (arrays of robots) is the law of fuse, and each robot's numbers are the same bits
    alone as in a batch."""
    rng = np.random.default_rng(11)
    problems = [random_problem(rng) for _ in range(20)]
    alone = []
    batch_args = []
    for prob in problems:
        terms = unicycle.imitation_terms(
            prob["x_t"],
            prob["horizon"],
            position=prob["position"],
            velocity=prob["velocity"],
            goal_delta=prob["goal_delta"],
            goal=prob["goal"],
            obstacle=prob["obstacle"],
        )
        args = []
        for t in terms:
            if t.jacobian.shape == (2, 2):
                cov = np.linalg.inv(t.precision)
                args.append((t.jacobian[0, 0], (cov[0, 0], cov[0, 1], cov[1, 1]), t.target, t.offset))
            else:
                args.append((*t.jacobian[0], t.precision[0, 0], t.target[0], t.offset[0]))
        f = unicycle.Fusion()
        for arg in args:
            if len(arg) == 4:
                f.add_isotropic(arg[0], unicycle.inv2(*arg[1]), arg[2], arg[3])
            else:
                f.add_row(*arg)
        x = np.array(f.solve(), dtype=float)
        np.testing.assert_allclose(x, unicycle.fuse(terms)[0], rtol=1e-6, atol=1e-9)
        alone.append(x)
        batch_args.append(args)
    f = unicycle.Fusion()
    for j, first in enumerate(batch_args[0]):
        col = [np.array([args[j][i] for args in batch_args]) for i in range(len(first))]
        if len(first) == 4:
            w = np.array([args[j][1] for args in batch_args]).T
            f.add_isotropic(col[0], unicycle.inv2(*w), col[2].T, col[3].T)
        else:
            f.add_row(*col)
    np.testing.assert_array_equal(np.column_stack(f.solve()), np.array(alone))


@pytest.fixture(scope="module")
def mixture_and_map():
    from lfd.bench.control import synthetic_mixture
    from lfd.world.maps import load_map

    m = load_map("task1")
    return synthetic_mixture(m, 6), m


def test_time_driven_step_is_the_documented_law(mixture_and_map):
    """One command of the policy equals the law assembled from the public pieces: GMR at s, s + h/2, s + h,
    imitation_terms, fuse, unicycle_command; and the precomputed retrieval equals live GMR."""
    mixture, m = mixture_and_map
    live = time_driven.TimeDrivenPolicy.for_map(mixture, m, TDS(retrieval="live", phase="clock"))
    table = time_driven.TimeDrivenPolicy.for_map(mixture, m, TDS(phase="clock"))
    s = np.linspace(0, live.duration, 37)
    mu_l, cov_l = live.retrieve(s)
    mu_t, cov_t = table.retrieve(s)
    np.testing.assert_allclose(mu_t, mu_l, atol=1e-3)
    np.testing.assert_allclose(cov_t, cov_l, atol=1e-4)
    rng = np.random.default_rng(2)
    h = live.settings.horizon
    for _ in range(10):
        t = rng.uniform(0, live.duration)
        odo = np.array([*rng.uniform(1, 5, 2), rng.uniform(-np.pi, np.pi), 0.3, 0.0])
        d_obs = rng.uniform(0.45, 1.5)
        bearing = rng.uniform(-0.5, 0.5)
        v, w = live.command(t, odo, d_obs, bearing)
        mu, cov = live.gmr.predict(np.array([[t], [t + h / 2], [t + h]]).clip(0, live.duration))
        sl = {var: live.gmr.output_slice(var) for var in ("position", "velocity", "goal_delta", "obstacle_distance")}
        blk = lambda row, var: (mu[row, sl[var]], cov[row][np.ix_(sl[var], sl[var])])
        kw = dict(
            position=blk(2, "position"), velocity=blk(1, "velocity"), goal_delta=blk(2, "goal_delta"), goal=m.goal
        )
        d_hat, d_var = blk(2, "obstacle_distance")
        var = d_var[0, 0] + live.settings.obstacle_noise**2
        floor = d_hat[0] - live.settings.obstacle_sigmas * np.sqrt(var)
        if d_obs < floor:
            n = -np.array([np.cos(odo[2] + bearing), np.sin(odo[2] + bearing)])
            kw["obstacle"] = (d_obs, n, floor, var / live.settings.obstacle_weight)
        x_star, _ = unicycle.fuse(unicycle.imitation_terms(odo[:2], h, **kw))
        expected = unicycle.unicycle_command(
            (x_star - odo[:2]) / h, odo[2], v_max=m.robot.v_max, omega_max=m.robot.omega_max
        )
        assert (v, w) == pytest.approx(expected, rel=1e-6, abs=1e-9)
        assert live.last_["obstacle_active"] == ("obstacle" in kw)


def test_phase_waits_for_a_lagging_robot(mixture_and_map):
    """With the progress phase a robot that does not move holds the phase back; with the clock it does not."""
    mixture, m = mixture_and_map
    stuck = np.array([*m.start_region.center, np.pi, 0.0, 0.0])
    progress = time_driven.TimeDrivenPolicy.for_map(mixture, m)
    clock = time_driven.TimeDrivenPolicy.for_map(mixture, m, TDS(phase="clock"))
    for k in range(100):
        progress.command(k * 0.05, stuck)
        clock.command(k * 0.05, stuck)
    assert clock.last_["phase"] == pytest.approx(99 * 0.05)
    assert progress.last_["phase"] < 0.5 * clock.last_["phase"]


def test_policy_parameters_are_checked(mixture_and_map):
    """Bad settings fail when the settings are made, in one line naming the class, the field and the value."""
    mixture, m = mixture_and_map
    with pytest.raises(
        ValueError, match=r"^TimeDrivenSettings.phase must be one of 'progress', 'clock', got 'sundial'$"
    ):
        TDS(phase="sundial")
    with pytest.raises(ValueError, match=r"^TimeDrivenSettings.horizon must be a positive number, got 0.0$"):
        TDS(horizon=0.0)
    with pytest.raises(ValueError, match=r"^TimeDrivenSettings.variables must be among .*, got \['speed'\]$"):
        TDS(variables=("position", "speed"))
    with pytest.raises(ValueError, match=r"^Limits.v_max must be a positive number, got nan$"):
        Limits(v_max=float("nan"))
    with pytest.raises(ValueError, match=r"^StateDrivenSettings.inputs must be among .*, got \['t'\]$"):
        SDS(inputs=("t",))
    with pytest.raises(ValueError, match=r"^StateDrivenSettings.inputs must be a sequence of names, got 'position'$"):
        SDS(inputs="position")
    with pytest.raises(ValueError, match=r"^StateDrivenSettings.tube_weight must be a number >= 0, got -1.0$"):
        SDS(tube_weight=-1.0)
    with pytest.raises(ValueError, match=r"^TimeDrivenPolicy takes TimeDrivenSettings, got StateDrivenSettings$"):
        time_driven.TimeDrivenPolicy.for_map(mixture, m, SDS())
    assert SDS(inputs=["position"]).inputs == ("position",)  # stored as a tuple: settings stay hashable
    v, w = state_driven.StateDrivenPolicy.for_map(mixture, m).command(0.0, np.array([1.5, 3.0, 0.0, 0.0, 0.0]), 1.0)
    assert 0 <= v <= m.robot.v_max and abs(w) <= m.robot.omega_max


def test_for_map_takes_the_maps_goal_limits_and_sensor(mixture_and_map):
    mixture, m = mixture_and_map
    policy = state_driven.StateDrivenPolicy.for_map(mixture, m, SDS(limits=Limits(v_max=0.1), tube_weight=3.0))
    assert policy.settings.limits == Limits(1.0 / m.command_rate, m.robot.v_max, m.robot.omega_max)
    assert policy.settings.sensor == m.sensor and policy.settings.tube_weight == 3.0
    np.testing.assert_array_equal(policy.goal, m.goal)


@pytest.mark.parametrize("kind", ["time", "state"])
def test_obstacle_term_pushes_away_never_pulls(mixture_and_map, kind):
    """An obstacle sensed straight ahead, much closer than the demonstrations were, slows the robot; one sensed
    farther away than they were changes nothing (the term is one-sided)."""
    mixture, m = mixture_and_map
    cls = time_driven.TimeDrivenPolicy if kind == "time" else state_driven.StateDrivenPolicy
    pol = (
        cls.for_map(mixture, m, TDS(obstacle_weight=50.0, phase="clock"))
        if kind == "time"
        else cls.for_map(mixture, m, SDS(obstacle_weight=50.0, inputs=("goal_delta",)))
    )
    free = (
        cls.for_map(mixture, m, TDS(obstacle_weight=0.0, phase="clock"))
        if kind == "time"
        else cls.for_map(mixture, m, SDS(obstacle_weight=0.0, inputs=("goal_delta",)))
    )
    start = m.start_region.center
    heading = float(np.arctan2(*(m.goal - start)[::-1]))
    odo = np.array([*start, heading, 0.3, 0.0])
    v_free, _ = free.command(5.0, odo, 0.45, 0.0)
    v_near, _ = pol.command(5.0, odo, 0.05, 0.0)
    assert pol.last_["obstacle_active"] and v_near < v_free
    assert pol.command(5.0, odo, 50.0, 0.0) == pytest.approx(free.command(5.0, odo, 50.0, 0.0))
    assert not pol.last_["obstacle_active"]
