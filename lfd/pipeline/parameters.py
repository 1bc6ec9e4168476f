"""Every parameter of the pipeline's stages, declared once: defaults, allowed values, limits, relations."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from lfd.data.channels import IDLE_SOURCES, VARIABLES
from lfd.data.sources.lasa_shapes import SHAPES as LASA_SHAPES
from lfd.evaluation.names import CONDITIONS, LOCALISATION, OBSTACLES
from lfd.params import Param, Relation, check
from lfd.pipeline.artifacts import is_plain_name
from lfd.policies import names as policy_names
from lfd.world.maps import SENSOR_KINDS, MapError, load_map


def _training_rows(n_demos: int, n_folds: int, n_samples: int) -> int:
    """Rows of the smallest training set of a demo-wise split (leave-one-out when n_folds >= n_demos)."""
    held = math.ceil(n_demos / min(n_folds, n_demos))
    return (n_demos - held) * n_samples


def _largest_k(n_components, k_max) -> int:
    return k_max if n_components == "auto" else n_components


#: The number of components the paper reports (§5: chosen by cross-validation), per task.
PAPER_K = {"task1": 6, "task2": 10}

#: Every declared parameter by name, in declaration order (filled stage by stage below).
PARAMS: dict[str, Param] = {}
#: Constraints between parameters.
RELATIONS: list[Relation] = []


def _declare(*params: Param, relations: Sequence[Relation] = ()) -> None:
    for p in params:
        if p.name in PARAMS:
            raise AssertionError(f"parameter {p.name!r} declared twice")
        PARAMS[p.name] = p
    RELATIONS.extend(relations)


def default(name: str):
    """The declared default of parameter ``name``."""
    return PARAMS[name].default


def check_parameters(values: Mapping, source: str, *, labels: Mapping[str, str] | None = None) -> None:
    """Check parameter values against their declarations (see :func:`lfd.params.check`).

    Parameters
    ----------
    values : mapping
        Parameter name -> value; names the pipeline does not declare are ignored.
    source : str
        Where the values come from (a file, ``"<sweep file>: run <name>"``); prefixes the message.
    labels : mapping, optional
        How to name a field in the message instead of its parameter name (e.g. ``{"n_samples": "--samples"}``).

    Raises
    ------
    ParameterError
        One line: the source, the field, the value and the allowed values.
    """
    check(values, source, PARAMS, RELATIONS, labels=labels)


# ---------------------------------------------------------------------------------------------------------------
# 1. Demonstrations (the simulator's demonstrator; other sources come in at stage 2)

#: Largest seed: seeds are stored as 64-bit integers.
SEED_MAX = 2**63 - 1


def _task_problem(value: str) -> str | None:
    try:
        load_map(value)
    except MapError as exc:
        return str(exc)
    return None


_declare(
    Param(
        "task",
        "task1",
        str,
        "map in params/ (task1: one obstacle, task2: two) or a map file",
        check=_task_problem,
        explains=True,
        allowed_text="a map name in params/ (task1, task2, ...) or a map YAML file",
    ),
    Param(
        "seed",
        0,
        int,
        "seed of the starts, idle times, sensor noise, EM initialisation and folds",
        low=0,
        high=SEED_MAX,
    ),
    Param("n_demos", 10, int, "training demonstrations (at least 2: model selection holds demos out)", low=2, high=500),
    Param("n_heldout", 3, int, "extra demonstrations kept for testing the GMR", low=0, high=500),
    Param(
        "odometry_noise",
        None,
        float,
        "std of odometry noise [m/s, rad/s]; None: the map's value",
        low=0.0,
        high=1.0,
        nullable=True,
    ),
    Param(
        "source",
        "sim",
        str,
        "where demonstrations come from: 'sim' (the demonstrator) or a path or glob of "
        "ROS bags or CSV files with the Turtlebot channels (lfd.data.loading.load_source)",
    ),
)


# ---------------------------------------------------------------------------------------------------------------
# 2. Preprocessing

FILTERS = ("savgol", "butter", "none")

_declare(
    Param("n_samples", 100, int, "samples per processed demo", low=2, high=2000),
    Param("filter", "savgol", str, "zero-phase noise filter: 'savgol', 'butter' or 'none'", choices=FILTERS),
    Param(
        "idle",
        "auto",
        str,
        "what the idle trim reads: 'controls' (v, omega), 'position' (x, y), 'none', or 'auto' (the controls "
        "when the demonstrations have them, else the positions, else none)",
        choices=IDLE_SOURCES,
    ),
    Param(
        "window",
        None,
        float,
        "savgol window [s]; None: 0.9 s, or a tenth of the shortest demonstration when that is shorter",
        low=0.001,
        high=60.0,
        nullable=True,
    ),
)


# ---------------------------------------------------------------------------------------------------------------
# 3. Encoding: K and EM

#: Largest number of components tried or fitted.
K_MAX = 64
METHODS = ("cv", "cv_loglik", "bic")
#: Variables every model needs: time in, position and velocity out (GMR retrieval, both policies, the check).
REQUIRED_VARIABLES = ("t", "position", "velocity")


_declare(
    Param(
        "n_components",
        "auto",
        int,
        "K, or 'auto' (cross-validation over k_min..k_max)",
        low=1,
        high=K_MAX,
        special=("auto",),
    ),
    Param("method", "cv", str, "selection curve: 'cv' (held-out GMR RMSE), 'cv_loglik' or 'bic'", choices=METHODS),
    Param("k_min", 2, int, "smallest K tried by 'auto'", low=1, high=K_MAX),
    Param("k_max", 12, int, "largest K tried by 'auto'", low=1, high=K_MAX),
    Param(
        "n_folds",
        10,
        int,
        "folds over demonstrations (a demo is never split; >= n_demos: leave-one-out)",
        low=2,
        high=500,
    ),
    Param(
        "variables",
        None,
        list,
        "variables of the data matrix; None: of the paper's t, position, velocity, obstacle_distance, goal_delta "
        "those the demonstrations' channels allow (all five for the robot's)",
        choices=tuple(VARIABLES),
        required_items=REQUIRED_VARIABLES,
        nullable=True,
    ),
    relations=(
        Relation(("k_min", "k_max"), lambda lo, hi: lo <= hi, "k_min must not exceed k_max"),
        Relation(
            ("n_components", "k_max", "n_demos", "n_folds", "n_samples"),
            lambda k, k_max, n, folds, samples: _largest_k(k, k_max) <= _training_rows(n, folds, samples),
            "the largest K must not exceed the rows of the smallest training fold "
            "((n_demos - held-out demos) * n_samples)",
        ),
    ),
)


# ---------------------------------------------------------------------------------------------------------------
# 4. Retrieval

_declare(Param("n_std", 2.0, float, "width of the drawn band, in standard deviations", low=0.1, high=10.0))


# ---------------------------------------------------------------------------------------------------------------
# 5. The paper's reference check (§5.2)

#: The policies of :mod:`lfd.policies.registry`, by name.
POLICIES = policy_names.NAMES
#: What ``--policy both`` runs: the paper's policy and its state-driven GMR counterpart.
BOTH_POLICIES = ("time", "state")

_declare(
    Param(
        "reference_demo", 1, int, "which training demo is the reference (the paper uses the second)", low=0, high=499
    ),
    Param(
        "policy",
        "time",
        str,
        "'time' (the paper's time-driven GMR), 'state' (GMR on the sensed state) or "
        "'stable' (a stable dynamical system distilled from the model, modulated by the sensed obstacle)",
        choices=POLICIES,
    ),
    relations=(
        Relation(
            ("reference_demo", "n_demos"),
            lambda ref, n: ref < n,
            "reference_demo must be less than n_demos (demos are numbered from 0)",
        ),
        Relation(
            ("policy", "variables"),
            lambda policy, v: policy != "state" or v is None or {"goal_delta", "obstacle_distance"} <= set(v),
            "the state-driven policy needs 'goal_delta' and 'obstacle_distance' among the variables",
        ),
    ),
)


#: Longest time axis [s] a model may have (a rollout's time limit is 60 s; the policy tabulates GMR over it).
MAX_DURATION = 3600.0


# ---------------------------------------------------------------------------------------------------------------
# 6. Closed loop from new starts

#: Most starts of one condition and region.
MAX_STARTS = 1000

_declare(
    Param("n_starts", 10, int, "starts in the demonstrations' start region", low=1, high=MAX_STARTS),
    Param("n_wide", 10, int, "starts in the wider region around it", low=0, high=MAX_STARTS),
    Param("n_moving", 5, int, "starts with the moving obstacle", low=0, high=MAX_STARTS),
    Param(
        "n_noise",
        0,
        int,
        "starts with sensor noise (odometry and depth), demonstrations' region",
        low=0,
        high=MAX_STARTS,
    ),
    Param("n_moving_noise", 0, int, "starts with the moving obstacle and sensor noise", low=0, high=MAX_STARTS),
    Param("more_policies", [], list, "further policies run on the same starts", choices=POLICIES),
    Param(
        "more_sensors",
        [],
        list,
        "further sensor kinds every policy runs with on the same starts, the map's sensor replaced by the kind's "
        "(lfd.world.maps.SENSOR_KINDS); each kind's metrics under sensors.<kind>",
        choices=tuple(SENSOR_KINDS),
    ),
    Param(
        "obstacles",
        "sensed",
        str,
        "what the policies know of the obstacles: 'sensed' (the scan, moving ones tracked from it) or 'map' "
        "(for studies: the map's moving box for every policy, its static boxes too for the stable one)",
        choices=OBSTACLES,
    ),
    Param(
        "localisation",
        "particles",
        str,
        "how a robot with noisy odometry knows its pose: 'particles' (a particle filter against the map), "
        "'dead_reckoning' or 'odometry' (the exact pose, for studies)",
        choices=LOCALISATION,
    ),
    Param(
        "grid_spacing",
        0.0,
        float,
        "cell size [m] of the success map over the whole free space (lfd.evaluation.grid); 0: no map",
        low=0.0,
        high=100.0,
        check=lambda v: None if v == 0 or v >= 0.01 else "must be 0 (no map) or at least 0.01 m",
        allowed_text="0 (no map) or a cell size in [0.01, 100] m",
    ),
    Param(
        "grid_headings", 8, int, "start headings per cell of the success map, evenly round the circle", low=1, high=64
    ),
    Param("grid_conditions", ["static"], list, "conditions of the success map", choices=CONDITIONS),
    Param(
        "ros",
        "off",
        str,
        "'on': the demonstrations' region's starts again on a ROS 1 graph, in lockstep (lfd ros try; Debian's ROS 1)",
        choices=("on", "off"),
    ),
    Param(
        "reference_store",
        "_references",
        str,
        "folder beside the run folder that keeps the demonstrator's "
        "planned path length per start for the runs beside it ('' plans in every run)",
        check=lambda v: None if is_plain_name(v) else "must be a plain folder name (no '/', not '.' or '..')",
        allowed_text="a plain folder name, or ''",
    ),
)


# ---------------------------------------------------------------------------------------------------------------
# 7. Incremental learning: new demonstrations into an existing model, without the old ones

#: Update methods of :func:`lfd.models.incremental.update`.
UPDATE_METHODS = ("em", "direct", "generative")
ON_OFF = ("on", "off")


def _forgetting_factors_problem(value) -> str | None:
    if not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v <= 1 for v in value):
        return "must hold numbers in (0, 1]"
    return None


def _shift_problem(value) -> str | None:
    if len(value) != 2 or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= 100 for v in value
    ):
        return "must be two numbers [dx, dy] in metres"
    return None


_declare(
    Param(
        "update_method",
        "em",
        str,
        "incremental update: 'em' (incremental EM over the model's summary and the "
        "new demos), 'direct' (old statistics held; Calinon & Billard) or 'generative' (refit on samples of the "
        "model plus the new demos)",
        choices=UPDATE_METHODS,
    ),
    Param(
        "forgetting",
        1.0,
        float,
        "factor on the old statistics at every update (1: keep everything)",
        low=0.001,
        high=1.0,
    ),
    Param(
        "forget",
        "on_novelty",
        str,
        "when the forgetting factor applies: 'on_novelty' (only at an update with a "
        "poorly explained demo: a changed world) or 'always' (every update)",
        choices=("always", "on_novelty"),
    ),
    Param("novelty", "on", str, "add components where new demos are poorly explained ('on' or 'off')", choices=ON_OFF),
    Param("merge", "on", str, "merge components that become redundant ('on' or 'off')", choices=ON_OFF),
    Param("n_orders", 3, int, "orders of adding the demos compared (the first: as recorded)", low=1, high=50),
    Param("n_new_demos", 5, int, "demonstrations recorded after the map change", low=2, high=500),
    Param(
        "box_shift",
        [0.0, -1.0],
        list,
        "map change: how far the first obstacle moves, [dx, dy] [m]",
        check=_shift_problem,
        allowed_text="two numbers [dx, dy] in metres",
    ),
    Param(
        "forgetting_factors",
        [1.0, 0.001],
        list,
        "forgetting factors compared after the map change",
        check=_forgetting_factors_problem,
        allowed_text="a list of numbers in (0, 1]",
    ),
)


# ---------------------------------------------------------------------------------------------------------------
# The LASA benchmark (notebook 07, lfd.studies.lasa_gmr)

_declare(
    Param("lasa_shapes", "all", str, "LASA shapes: 'all' or comma-separated names (lfd.data.sources.lasa.SHAPES)"),
    Param("lasa_k", 8, int, "K of every LASA shape's GMM on (t, x, y)", low=1, high=K_MAX),
    Param("lasa_samples", 200, int, "samples per processed LASA demonstration", low=2, high=2000),
)


# ---------------------------------------------------------------------------------------------------------------
# Notebook 08: the LASA benchmark of stable dynamical systems (lfd.studies.lasa_benchmark)

LASA_METHODS = ("time_gmr", "state_gmr", "seds", "lpv", "clf_dm", "gmr", "dmp")

_declare(
    Param("shapes", [], list, "LASA shapes of notebook 08 ([]: all 30)", choices=LASA_SHAPES),
    Param(
        "methods",
        ["time_gmr", "state_gmr", "seds", "clf_dm", "gmr", "dmp"],
        list,
        "methods of the LASA benchmark (lfd.studies.lasa_benchmark.METHODS)",
        choices=LASA_METHODS,
    ),
    Param("n_random", 100, int, "random starts per LASA shape", low=0, high=10_000),
    Param(
        "horizon",
        6.0,
        float,
        "LASA integration time / demonstration duration (lasa_benchmark.HORIZON)",
        low=0.1,
        high=100.0,
    ),
)


# ---------------------------------------------------------------------------------------------------------------
# Notebook 09: one skill across a map family's layouts (lfd.studies.new_layouts)


def _curve_layouts_problem(value) -> str | None:
    if not value or not all(isinstance(v, int) and not isinstance(v, bool) and 2 <= v <= 200 for v in value):
        return "must hold whole numbers of training layouts from 2 to 200"
    return None


_declare(
    Param("family", "task2_family", str, "map family in params/ (task1_family, task2_family) or a family file"),
    Param("test_seed", 1, int, "seed of the new layouts (not the training seed)", low=0, high=SEED_MAX),
    Param("n_layouts", 10, int, "training layouts drawn from the family", low=2, high=200),
    Param("n_per_layout", 2, int, "demonstrations per training layout", low=1, high=50),
    Param(
        "tp_components",
        "auto",
        int,
        "K of the TP-GMM, or 'auto' (chosen on held-out layouts)",
        low=1,
        high=K_MAX,
        special=("auto",),
    ),
    Param("tp_frames", "auto", str, "frames of the TP-GMM, comma-separated (world,goal,box0_lo,...), or 'auto'"),
    Param("n_test_layouts", 20, int, "new layouts in the closed loop", low=1, high=1000),
    Param("layout_starts", 2, int, "starts per new layout", low=1, high=100),
    Param(
        "relearn",
        "off",
        str,
        "also the GMM retrained on 2 demonstrations of each new layout ('on' or 'off')",
        choices=ON_OFF,
    ),
    Param(
        "known_boxes",
        "on",
        str,
        "the policies' guards also know the layout's boxes, which the TP-GMM is given as its task parameters "
        "('on' or 'off': the scan alone)",
        choices=ON_OFF,
    ),
    Param(
        "curve_layouts",
        [2, 5, 10],
        list,
        "training layouts of the learning curve's points",
        check=_curve_layouts_problem,
        allowed_text="a list of whole numbers from 2 to 200",
    ),
    Param("curve_test_layouts", 10, int, "new layouts of the learning curve", low=1, high=1000),
)

#: Every parameter's declared default.
DEFAULTS = {name: p.default for name, p in PARAMS.items()}
