"""Rerun recordings of a run: map, demonstrations, GMM, GMR tube, controls and closed-loop rollouts.

The only module that imports ``rerun`` (pinned: ``rerun-sdk==0.41.0``; a viewer reads recordings of its own and
the previous minor version only, so open them with the ``rerun`` of this environment, ``lfd view``).

Every notebook of a run writes its own ``<run_dir>/recordings/<notebook>.rrd``; all of them carry the same
recording id, derived deterministically from the run's name (:func:`recording_id`), so the viewer merges them
into one recording when they are opened together, and the run's name as the recording's name. Each file holds
the layout the viewer shows (:func:`blueprint`), the y-up transform of ``world`` and the static map, so any one
of them also opens alone. Each file is written to a temporary name and renamed when the :class:`Recorder`
closes, so a crashed notebook never leaves a half-written recording behind.

Entity tree (2-D world in metres, ROS frame: x forward/right on the map, y up)::

    world                                     static transform mirroring y: rerun's 2-D views draw y down
    world/map/{arena, obstacles, goal, start_region, moving_obstacle}
    world/demos/{raw, processed}/<i>          line strips of each demonstration; .../processed/<i>/now on "time"
    world/gmm/components/<k>                  1-sigma and 2-sigma covariance outlines, labelled k on the outer one
    world/gmm/centers
    world/gmr/{mean, tube}                    GMR mean path and its 2-sigma outlines; world/gmr/now on "time"
    controls/{computed, recorded}/{v, omega}  scalars on the "time" timeline [s], named and coloured series
    world/rollouts/<group>/<outcome>/{paths, poses, headings}  a group of rollouts (notebook 06: one condition and
                                              start region), one entity per outcome; poses, headings on "time"
    world/rollouts/<group>/<i>/{path, pose, heading}  one rollout (notebook 05's reference run)
    world/perception/<group>/{particles, estimate, truth, tracks, track_velocities}  what one robot knew over a
                                              run (notebook 06): its particle cloud and estimate beside its true
                                              pose, its tracked footprints and their velocities, on "time"
    world/grid/<policy>/<condition>           a success map (lfd.evaluation.grid): an image under the map, one
                                              pixel per cell coloured by its success rate (the main policy's
                                              static map on top)
    world/rollouts/grid/<policy>/<condition>/<cell>/<outcome>/...  the rollouts of one cell of a success map
                                              (``lfd view RUN --cell X Y``)
    notes/{legend, gmm}                       markdown: what each colour means; the components' priors

Times are logged on the timeline ``time`` as durations in seconds (the demo's or rollout's own clock).
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import lazy, require
from lfd.viz.ellipses import ellipse_outlines

rr = lazy("rerun")
rrb = lazy("rerun.blueprint")

if TYPE_CHECKING:
    import rerun
    import rerun.blueprint


APPLICATION_ID = "lfd"
TIMELINE = "time"
RECORDINGS_DIR = "recordings"
#: The world's transform: x stays, y is mirrored, so that y points up in rerun's 2-D views (which draw y down).
WORLD_SCALE = (1.0, -1.0, 1.0)
# Fixed namespace so the same run name always maps to the same recording id, on any machine.
_NAMESPACE = uuid.UUID("5f0c1d2e-8a3b-4c6d-9e7f-0a1b2c3d4e5f")

_COLORS = {
    "obstacle": (90, 90, 90),
    "arena": (40, 40, 40),
    "goal": (220, 40, 40, 150),
    "start": (60, 160, 60),
    "moving": (120, 60, 160),
    "raw": (150, 150, 150),
    "processed": (30, 110, 200),
    "gmm": (240, 140, 20),
    "gmr": (200, 20, 120),
    "tube": (225, 140, 190),
    "computed": (30, 110, 200),
    "recorded": (240, 140, 20),
    "unknown": (150, 150, 150),
    "particles": (30, 110, 200),
    "estimate": (10, 60, 160),
    "truth": (20, 20, 20),
    "track": (200, 60, 200),
}
#: Rollout outcomes (as :class:`lfd.evaluation.rollout.Rollout` names them), their colour and what the legend says.
OUTCOMES = {"goal": ((20, 150, 60), "green"), "contact": ((215, 35, 35), "red"), "timeout": ((235, 150, 0), "amber")}
LEGEND = f"""\
**Map**: walls and obstacles (grey), the goal and its tolerance (red disc), where demonstrations start (green box).

**Demonstrations**: as recorded (grey), processed (blue, drawn over the rollouts).

**GMM**: each component's 1\u03c3 and 2\u03c3 outlines in x, y (orange), labelled with its index k; priors under \
*GMM components*.

**GMR**: the mean path (magenta) and its 2\u03c3 tube; the dot and outline at the time cursor.

**Rollouts**: reached the goal ({OUTCOMES["goal"][1]}), collided ({OUTCOMES["contact"][1]}), timed out \
({OUTCOMES["timeout"][1]}); path, robot position and heading at the time cursor; failures over successes.

**Success maps** (Rollouts tab): each cell of the free space coloured by the share of its start headings that \
reached the goal, red 0 to green 1 (hide one in the entity tree to see the next); `lfd view RUN --cell X Y` adds \
the rollouts from the cell at (X, Y) m.

**Controls**: computed (blue) and recorded (orange) v [m/s] and \u03c9 [rad/s].

**Perception**: one robot's particle cloud (blue dots) and pose estimate (dark blue) beside its true pose (black), \
its tracked footprints (magenta boxes) and their velocities (arrows, the distance covered in 1 s).

Each demonstration and rollout runs on its own clock from 0 on the `time` timeline [s].
"""
# Larger draws on top: rollouts at the bottom (failures above successes), the demonstrations and the model over
# them, the moving markers on top of everything.
_DRAW_ORDER = {
    "grid": 5.0,
    "map": 10.0,
    "rollout": 20.0,
    "rollout_failed": 21.0,
    "raw": 30.0,
    "processed": 31.0,
    "gmm": 35.0,
    "tube": 36.0,
    "gmr": 37.0,
    "now": 40.0,
    "pose": 41.0,
    "heading": 42.0,
}
_SERIES = {"v": "v [m/s]", "omega": "\u03c9 [rad/s]"}
_MAP_VIEWS = {
    "Demonstrations": ["/world/demos/**"],
    "GMM": ["/world/demos/processed/**", "/world/gmm/**"],
    "GMR": ["/world/demos/processed/**", "/world/gmr/**"],
    "Rollouts": ["/world/grid/**", "/world/rollouts/**", "/world/demos/processed/**"],
    "Perception": ["/world/perception/**"],
}


class RecordingError(ValueError):
    """A run folder without recordings, a recording file that cannot be read, or no way to show it."""


def recording_id(run_name: str) -> str:
    """The recording id of a run: a UUID derived from its name, the same in every notebook and process."""
    if not run_name:
        raise ValueError("a recording needs a non-empty run name")
    return str(uuid.uuid5(_NAMESPACE, str(run_name)))


def blueprint(active_tab: str = "Rollouts") -> rerun.blueprint.Blueprint:
    """The viewer layout every recording carries.

    Left, one tab per stage on the map (y up through the ``world`` transform): demonstrations, GMM, GMR and
    rollouts, each over the map; right, computed and recorded v and omega overlaid in one plot each, and the
    notes (what the colours mean, the component priors). The time panel shows the ``time`` timeline.

    View and container ids are derived from their place in the layout, so every file carries the same one.
    """
    if active_tab not in _MAP_VIEWS:
        raise ValueError(f"active_tab must be one of {sorted(_MAP_VIEWS)}, got {active_tab!r}")
    # The moving box belongs with the rollouts that met it; elsewhere it would pass for a fixed obstacle.
    maps = [
        rrb.Spatial2DView(
            name=name,
            origin="/",
            contents=[f"+ {p}" for p in ["/world", "/world/map/**", *extra]]
            + ([] if name in ("Rollouts", "Perception") else ["- /world/map/moving_obstacle"]),
        )
        for name, extra in _MAP_VIEWS.items()
    ]
    plots = [
        rrb.TimeSeriesView(
            name=label,
            origin="/",
            contents=[f"+ /controls/{kind}/{series}" for kind in ("computed", "recorded")],
            plot_legend=rrb.PlotLegend(corner="RightBottom"),
        )
        for series, label in _SERIES.items()
    ]
    notes = rrb.Tabs(
        rrb.TextDocumentView(name="Legend", origin="/notes/legend"),
        rrb.TextDocumentView(name="GMM components", origin="/notes/gmm"),
    )
    root = rrb.Horizontal(
        rrb.Tabs(*maps, active_tab=active_tab), rrb.Vertical(*plots, notes, row_shares=[2, 2, 1]), column_shares=[3, 2]
    )
    _stable_ids(root, "root")
    return rrb.Blueprint(
        root, rrb.TimePanel(timeline=TIMELINE, state="collapsed", play_state="paused"), collapse_panels=True
    )


def _stable_ids(part, where: str) -> None:
    part.id = uuid.uuid5(_NAMESPACE, where)
    for i, child in enumerate(getattr(part, "contents", None) or []):
        if isinstance(child, (rrb.Container, rrb.View)):
            _stable_ids(child, f"{where}/{i}")


class Recorder:
    """Writes one ``.rrd`` file of a run (a context manager).

    Parameters
    ----------
    path : path
        The ``.rrd`` file to write; it appears only when the recorder closes without error, readable as the
        umask says.
    run_name : str
        Name of the run; gives the recording id shared by every file of the run and the recording's name.
    world_map : lfd.world.maps.Map, optional
        Logged first (:meth:`log_map`), so the file shows the map even when opened alone.
    """

    def __init__(self, path: str | os.PathLike, run_name: str, world_map=None):
        self.path = Path(path)
        self.run_name = str(run_name)
        self.recording_id = recording_id(self.run_name)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # rerun creates the file itself, with the umask's mode (a mkstemp file would stay 0600).
        self._tmp = self.path.with_name(f".{self.path.name}.{uuid.uuid4().hex[:12]}.tmp")
        # No default recording properties: they hold the wall-clock start time. The name is sent below.
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id, send_properties=False)
        self.stream.set_log_time_enabled(False)
        self.stream.set_log_tick_enabled(False)
        self.stream.save(self._tmp)
        self._closed = False
        self.stream.send_blueprint(blueprint(), make_active=True, make_default=True)
        self.stream.send_recording_name(self.run_name)
        self.stream.log("world", rr.Transform3D(scale=WORLD_SCALE), static=True)
        self.stream.log("notes/legend", rr.TextDocument(LEGEND, media_type=rr.MediaType.MARKDOWN), static=True)
        if world_map is not None:
            self.log_map(world_map)

    # -- lifecycle -------------------------------------------------------------------------------------------
    def close(self, *, keep: bool = True) -> Path | None:
        """Flush and close; rename the file into place if ``keep`` else delete it."""
        if self._closed:
            return self.path if keep else None
        self._closed = True
        self.stream.flush()
        self.stream.disconnect()
        del self.stream
        if keep:
            os.replace(self._tmp, self.path)
            return self.path
        self._tmp.unlink(missing_ok=True)
        return None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep=exc_type is None)

    # -- logging helpers -------------------------------------------------------------------------------------
    def _series(self, entity: str, t: np.ndarray, archetype_columns) -> None:
        t = np.asarray(t, dtype=float)
        self.stream.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=archetype_columns)

    def log_map(self, m) -> None:
        """The walls, obstacles, goal and start region of a :class:`lfd.world.maps.Map` (static).

        rerun draws boxes as outlines; walls and obstacles are drawn as outlines as thick as the box, shrunk by
        half that, so they show solid and as large as they are.
        """
        w, h = m.arena_size
        t = m.wall_thickness
        self.stream.log(
            "world/map/arena",
            rr.LineStrips2D(
                [
                    [
                        [-t / 2, -t / 2],
                        [w + t / 2, -t / 2],
                        [w + t / 2, h + t / 2],
                        [-t / 2, h + t / 2],
                        [-t / 2, -t / 2],
                    ]
                ],
                radii=[t / 2],
                colors=[_COLORS["arena"]],
                draw_order=_DRAW_ORDER["map"],
            ),
            static=True,
        )
        if m.boxes:
            self.stream.log("world/map/obstacles", _solid_boxes(m.boxes, _COLORS["obstacle"]), static=True)
        self.stream.log(
            "world/map/goal",
            rr.Points2D(
                [np.asarray(m.goal, float)],
                radii=[m.goal_tolerance],
                colors=[_COLORS["goal"]],
                labels=["goal"],
                draw_order=_DRAW_ORDER["map"],
            ),
            static=True,
        )
        sr = m.start_region
        self.stream.log(
            "world/map/start_region",
            rr.Boxes2D(
                mins=[[sr.xmin, sr.ymin]],
                sizes=[[sr.xmax - sr.xmin, sr.ymax - sr.ymin]],
                radii=[0.01],
                colors=[_COLORS["start"]],
                labels=["demo starts"],
                draw_order=_DRAW_ORDER["map"],
            ),
            static=True,
        )

    def log_moving_obstacle(self, t: np.ndarray, boxes) -> None:
        """Footprints of the moving obstacle (``lfd.world.maps.Box`` per time ``t`` (n,) [s])."""
        mins = np.array([[b.xmin, b.ymin] for b in boxes], dtype=float)
        sizes = np.array([[b.xmax - b.xmin, b.ymax - b.ymin] for b in boxes], dtype=float)
        entity = "world/map/moving_obstacle"
        self.stream.log(
            entity,
            rr.Boxes2D.from_fields(
                colors=[_COLORS["moving"]],
                radii=[float(sizes.min()) / 4],
                labels=["moving obstacle"],
                draw_order=_DRAW_ORDER["map"],
            ),
            static=True,
        )
        # Shrunk by the outline's half width, as the static obstacles (see log_map).
        self._series(
            entity, t, rr.Boxes2D.columns(half_sizes=sizes / 2 - float(sizes.min()) / 4, centers=mins + sizes / 2)
        )

    def log_demos(self, demos, kind: str = "raw") -> None:
        """Each demonstration's path as a static line strip under ``world/demos/<kind>/<i>``.

        Parameters
        ----------
        demos : sequence of lfd.data.Demonstration or ndarray (n, 2)
            Demonstrations (their channels x, y) or plain paths [m].
        kind : {"raw", "processed"}
        """
        if kind not in ("raw", "processed"):
            raise ValueError(f"demo kind must be 'raw' or 'processed', got {kind!r}")
        for i, d in enumerate(demos):
            xy = (
                np.asarray(d, float)[:, :2]
                if isinstance(d, (np.ndarray, list, tuple))
                else np.column_stack([d["x"], d["y"]])
            )
            self.stream.log(
                f"world/demos/{kind}/{i}",
                rr.LineStrips2D(
                    [xy], colors=[_COLORS[kind]], radii=[0.01 if kind == "raw" else 0.015], draw_order=_DRAW_ORDER[kind]
                ),
                static=True,
            )

    def log_demo_timeseries(self, demo, index: int, kind: str = "processed") -> None:
        """The demo's position over its own time, ``world/demos/<kind>/<i>/now`` on the time timeline."""
        t = np.asarray(demo["t"], float)
        xy = np.column_stack([demo["x"], demo["y"]])
        entity = f"world/demos/{kind}/{index}/now"
        self.stream.log(
            entity,
            rr.Points2D.from_fields(colors=[_COLORS[kind]], radii=[0.05], draw_order=_DRAW_ORDER["now"]),
            static=True,
        )
        self._series(entity, t, rr.Points2D.columns(positions=xy))

    def log_gmm(
        self,
        means: np.ndarray,
        covariances: np.ndarray,
        weights: np.ndarray | None = None,
        n_sigmas: tuple[float, ...] = (1.0, 2.0),
    ) -> None:
        """GMM components projected on (x, y): outlines at each of ``n_sigmas`` under world/gmm/components/<k>.

        Parameters
        ----------
        means : ndarray, shape (k, 2)
            Component means [m] in the plane.
        covariances : ndarray, shape (k, 2, 2)
            Their (x, y) covariance blocks [m^2].
        weights : ndarray, shape (k,), optional
            Priors, listed with the means in the markdown note ``notes/gmm``.

        Only the outermost outline of each component carries a label (its index ``k``), so labels do not pile
        up where components overlap.
        """
        means = np.atleast_2d(np.asarray(means, float))
        n_sigmas = tuple(sorted(n_sigmas))
        outlines = [ellipse_outlines(means, covariances, s) for s in n_sigmas]
        for k in range(len(means)):
            self.stream.log(
                f"world/gmm/components/{k}",
                rr.LineStrips2D(
                    [o[k] for o in outlines],
                    colors=[_COLORS["gmm"]],
                    radii=[0.008],
                    labels=[""] * (len(outlines) - 1) + [str(k)],
                    draw_order=_DRAW_ORDER["gmm"],
                ),
                static=True,
            )
        self.stream.log(
            "world/gmm/centers",
            rr.Points2D(means, colors=[_COLORS["gmm"]], radii=[0.03], draw_order=_DRAW_ORDER["gmm"]),
            static=True,
        )
        rows = [
            f"| {k} | {'' if weights is None else f'{weights[k]:.3f}'} | {x:.2f} | {y:.2f} |"
            for k, (x, y) in enumerate(means)
        ]
        sigmas = " and ".join(f"{s:g}" for s in n_sigmas)
        text = "\n".join(
            [
                f"**{len(means)} components** (outlines at {sigmas} \u03c3 in x, y)",
                "",
                "| k | prior | mean x [m] | mean y [m] |",
                "|---|---|---|---|",
                *rows,
            ]
        )
        self.stream.log("notes/gmm", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def log_gmr(
        self, t: np.ndarray, mean: np.ndarray, covariance: np.ndarray, n_sigma: float = 2.0, n_outlines: int = 25
    ) -> None:
        """The GMR mean path and its ``n_sigma`` tube.

        Parameters
        ----------
        t : ndarray, shape (n,)
            Query times [s].
        mean : ndarray, shape (n, 2)
            GMR position mean [m].
        covariance : ndarray, shape (n, 2, 2)
            GMR position covariance [m^2].

        Logs ``world/gmr/mean`` (static strip), ``world/gmr/tube`` (static: ``n_outlines`` covariance outlines
        along the path, which show the tube with its orientation) and ``world/gmr/now`` (the mean and its outline
        on the time timeline).
        """
        t = np.asarray(t, float)
        mean = np.asarray(mean, float)
        covariance = np.asarray(covariance, float)
        self.stream.log(
            "world/gmr/mean",
            rr.LineStrips2D([mean], colors=[_COLORS["gmr"]], radii=[0.015], draw_order=_DRAW_ORDER["gmr"]),
            static=True,
        )
        pick = np.unique(np.linspace(0, len(t) - 1, min(n_outlines, len(t))).round().astype(int))
        outlines = ellipse_outlines(mean[pick], covariance[pick], n_sigma)
        self.stream.log(
            "world/gmr/tube",
            rr.LineStrips2D(list(outlines), colors=[_COLORS["tube"]], radii=[0.006], draw_order=_DRAW_ORDER["tube"]),
            static=True,
        )
        self.stream.log(
            "world/gmr/now",
            rr.Points2D.from_fields(colors=[_COLORS["gmr"]], radii=[0.06], draw_order=_DRAW_ORDER["pose"]),
            static=True,
        )
        self._series("world/gmr/now", t, rr.Points2D.columns(positions=mean))
        self.stream.log(
            "world/gmr/now/tube",
            rr.LineStrips2D.from_fields(colors=[_COLORS["gmr"]], radii=[0.008], draw_order=_DRAW_ORDER["pose"]),
            static=True,
        )
        every = ellipse_outlines(mean, covariance, n_sigma, n_points=32)
        self._series("world/gmr/now/tube", t, rr.LineStrips2D.columns(strips=list(every)))

    def log_controls(self, t: np.ndarray, v: np.ndarray, omega: np.ndarray, kind: str = "computed") -> None:
        """Linear v [m/s] and angular omega [rad/s] commands at times t (n,) [s], ``controls/<kind>/{v,omega}``.

        Each series is named (``computed v [m/s]``, ...) and coloured by kind, the same in both plots.
        """
        if kind not in ("computed", "recorded"):
            raise ValueError(f"control kind must be 'computed' or 'recorded', got {kind!r}")
        t = np.asarray(t, float)
        for name, values in (("v", v), ("omega", omega)):
            values = np.asarray(values, float)
            if values.shape != t.shape:
                raise ValueError(f"controls {name}: shape {values.shape} does not match times {t.shape}")
            entity = f"controls/{kind}/{name}"
            self.stream.log(
                entity,
                rr.SeriesLines(names=[f"{kind} {_SERIES[name]}"], colors=[_COLORS[kind]], widths=[2.0]),
                static=True,
            )
            self._series(entity, t, rr.Scalars.columns(scalars=values))

    def log_rollout(self, group: str, index: int, t: np.ndarray, poses: np.ndarray, outcome: str | None = None) -> None:
        """One closed-loop rollout: its static path, and its pose and heading over time, coloured by outcome.

        Parameters
        ----------
        group : str
            E.g. ``"static/demo"`` or ``"moving/wide"`` (condition and start region); may contain ``/``.
        t : ndarray, shape (n,)
            Rollout times [s].
        poses : ndarray, shape (n, 3)
            x [m], y [m], theta [rad].
        outcome : {"goal", "contact", "timeout"}, optional
            ``Rollout.outcome``: green, red, amber (:data:`OUTCOMES`); grey if not given.

        Logs ``world/rollouts/<group>/<index>/{path, pose, heading}``.
        """
        color, path_style, order = _rollout_style(outcome)
        t = np.asarray(t, float)
        poses = np.asarray(poses, float)
        base = f"world/rollouts/{group}/{index}"
        self.stream.log(
            f"{base}/path",
            rr.LineStrips2D([poses[:, :2]], colors=[path_style[0]], radii=[path_style[1]], draw_order=order),
            static=True,
        )
        self.stream.log(
            f"{base}/pose",
            rr.Points2D.from_fields(colors=[color], radii=[0.06], draw_order=_DRAW_ORDER["pose"]),
            static=True,
        )
        self._series(f"{base}/pose", t, rr.Points2D.columns(positions=poses[:, :2]))
        heading = _heading_arrows(poses[:, 2])
        self.stream.log(
            f"{base}/heading",
            rr.Arrows2D.from_fields(colors=[color], radii=[0.012], draw_order=_DRAW_ORDER["heading"]),
            static=True,
        )
        self._series(f"{base}/heading", t, rr.Arrows2D.columns(origins=poses[:, :2], vectors=heading))

    def log_rollouts(self, group: str, runs) -> None:
        """A group of closed-loop rollouts (e.g. one condition and start region): one entity per outcome.

        A run's hundreds of rollouts as entities of their own are thousands of entities, which the viewer draws
        slowly (the web viewer's software renderer misplaced parts of the scene for notebook 06's 660 rollouts,
        ~2,000 entities); batched, each outcome of a group is three entities whatever the number of rollouts.

        Parameters
        ----------
        group : str
            E.g. ``"static/demo"`` or ``"stable/moving/demo"``; may contain ``/``.
        runs : sequence of (t, poses, outcome)
            Per rollout its times (n_i,) [s], poses (n_i, 3) (x [m], y [m], theta [rad]) and
            ``Rollout.outcome`` (or None), as for :meth:`log_rollout`.

        Logs ``world/rollouts/<group>/<outcome>/{paths, poses, headings}``: the paths (static), and at every
        time any of them has, each robot's pose and heading; a robot whose run has ended stays where it ended
        (one before its first time shows at its start).
        """
        by_outcome: dict = {}
        for t, poses, outcome in runs:
            _rollout_style(outcome)  # an unknown outcome fails before anything is logged
            by_outcome.setdefault(outcome, []).append((np.asarray(t, float), np.asarray(poses, float)))
        for outcome, members in by_outcome.items():
            color, path_style, order = _rollout_style(outcome)
            base = f"world/rollouts/{group}/{outcome or 'unknown'}"
            self.stream.log(
                f"{base}/paths",
                rr.LineStrips2D(
                    [p[:, :2] for _, p in members], colors=[path_style[0]], radii=[path_style[1]], draw_order=order
                ),
                static=True,
            )
            times = np.unique(np.concatenate([t for t, _ in members]))
            # (len(times), n, 3): each robot's latest pose at each time
            at = np.stack(
                [p[np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)] for t, p in members], axis=1
            )
            n = len(members)
            xy = at[..., :2].reshape(-1, 2)
            heading = _heading_arrows(at[..., 2].ravel())
            lengths = np.full(len(times), n)
            self.stream.log(
                f"{base}/poses",
                rr.Points2D.from_fields(colors=[color], radii=[0.06], draw_order=_DRAW_ORDER["pose"]),
                static=True,
            )
            self._series(f"{base}/poses", times, rr.Points2D.columns(positions=xy).partition(lengths))
            self.stream.log(
                f"{base}/headings",
                rr.Arrows2D.from_fields(colors=[color], radii=[0.012], draw_order=_DRAW_ORDER["heading"]),
                static=True,
            )
            self._series(f"{base}/headings", times, rr.Arrows2D.columns(origins=xy, vectors=heading).partition(lengths))

    def log_perception(self, group: str, trace_columns, perception: dict) -> None:
        """What one robot knew over a run (:func:`lfd.evaluation.rollout.record_perception`).

        Parameters
        ----------
        group : str
            E.g. ``"moving+noise/demo"``.
        trace_columns : ndarray (n, 5)
            The run's trace columns t, x, y, x_est, y_est (``Rollout.columns``).
        perception : dict
            ``t``, ``particles``, ``track_position``, ``track_velocity``, ``track_half_size``, ``track_valid``.

        Logs ``world/perception/<group>/{particles, estimate, truth, tracks, track_velocities}`` on ``time``.
        """
        base = f"world/perception/{group}"
        t_run = np.asarray(trace_columns[:, 0], float)
        for name, cols, radius in (("truth", [1, 2], 0.03), ("estimate", [3, 4], 0.025)):
            self.stream.log(
                f"{base}/{name}",
                rr.Points2D.from_fields(colors=[_COLORS[name]], radii=[radius], draw_order=_DRAW_ORDER["heading"] + 1),
                static=True,
            )
            self._series(f"{base}/{name}", t_run, rr.Points2D.columns(positions=trace_columns[:, cols]))
        t = np.asarray(perception["t"], float)
        if len(t) == 0:
            return
        particles = np.asarray(perception["particles"], float)
        if particles.size:
            self.stream.log(
                f"{base}/particles",
                rr.Points2D.from_fields(colors=[_COLORS["particles"]], radii=[0.008], draw_order=_DRAW_ORDER["pose"]),
                static=True,
            )
            lengths = np.full(len(t), particles.shape[1])
            self._series(
                f"{base}/particles",
                t,
                rr.Points2D.columns(positions=particles[..., :2].reshape(-1, 2)).partition(lengths),
            )
        valid = np.asarray(perception["track_valid"], bool)
        pos = np.asarray(perception["track_position"], float)[valid]
        half = np.asarray(perception["track_half_size"], float)[valid]
        vel = np.asarray(perception["track_velocity"], float)[valid]
        lengths = valid.sum(axis=1)
        self.stream.log(
            f"{base}/tracks",
            rr.Boxes2D.from_fields(colors=[_COLORS["track"]], radii=[0.015], draw_order=_DRAW_ORDER["pose"]),
            static=True,
        )
        self._series(f"{base}/tracks", t, rr.Boxes2D.columns(half_sizes=half, centers=pos).partition(lengths))
        self.stream.log(
            f"{base}/track_velocities",
            rr.Arrows2D.from_fields(colors=[_COLORS["track"]], radii=[0.012], draw_order=_DRAW_ORDER["heading"]),
            static=True,
        )
        self._series(f"{base}/track_velocities", t, rr.Arrows2D.columns(origins=pos, vectors=vel).partition(lengths))

    def log_success_maps(self, result, *, main: str | None = None) -> None:
        """Every success map of ``result`` (an :class:`lfd.evaluation.grid.GridResult`) as an image under the map,
        ``world/grid/<policy>/<condition>``: one pixel per cell placed on its cell [m], coloured red (0) to green
        (1) by the cell's success rate, cells outside the grid clear; ``main``'s static map drawn on top."""
        g = result.grid
        x0, _, y0, _ = g.extent()
        for k, (policy, condition) in enumerate(result.runs):
            top = policy == main and condition == "static"
            entity = f"world/grid/{policy}/{condition}"
            # pixel (column, row) covers the cell (ix, iy): scaled by the spacing, from the grid's corner; row 0 is
            # the bottom row, which the world's mirrored y draws at the bottom
            self.stream.log(
                entity, rr.Transform3D(translation=[x0, y0, 0.0], scale=[g.spacing, g.spacing, 1.0]), static=True
            )
            self.stream.log(
                entity,
                rr.Image(
                    success_rgba(result, policy, condition),
                    color_model="RGBA",
                    draw_order=_DRAW_ORDER["grid"] + (1.0 if top else -0.01 * k),
                ),
                static=True,
            )

    def log_grid_cell(self, result, cell: int, policy: str, condition: str, runs) -> None:
        """The rollouts ``runs`` (:class:`lfd.evaluation.rollout.Rollout`) from cell ``cell`` of ``result``'s
        grid, as :meth:`log_rollouts` under ``rollouts/grid/<policy>/<condition>/cell_<ix>_<iy>``."""
        iy, ix = (int(v) for v in result.grid.cells[cell])
        self.log_rollouts(
            f"grid/{policy}/{condition}/cell_{ix}_{iy}",
            [(r.column("t"), r.columns(["x", "y", "theta"]), r.outcome) for r in runs],
        )


def success_rgba(result, policy: str, condition: str = "static") -> np.ndarray:
    """The success map as RGBA (ny, nx, 4) uint8, row 0 the bottom row of cells, red (0) to green (1) through
    amber; cells outside the grid transparent."""
    rate = result.cell_map(policy, condition)
    low, mid, high = (np.array(c, dtype=float) for c in ((215, 35, 35), (245, 200, 60), (20, 150, 60)))
    r = np.nan_to_num(rate)[..., None]
    rgb = np.where(r < 0.5, low + (mid - low) * (2 * r), mid + (high - mid) * (2 * r - 1))
    alpha = np.where(np.isfinite(rate), 200, 0)[..., None]
    return np.concatenate([rgb, alpha], axis=-1).round().astype(np.uint8)


def _heading_arrows(theta: np.ndarray) -> np.ndarray:
    """Arrows (n, 2) [m] along headings ``theta`` (n,) [rad], 0.3 m long (about two robot radii)."""
    return 0.3 * np.column_stack([np.cos(theta), np.sin(theta)])


def _rollout_style(outcome: str | None):
    """Colour, path colour and radius, and draw order of a rollout with ``outcome``."""
    if outcome is not None and outcome not in OUTCOMES:
        raise ValueError(f"rollout outcome must be one of {sorted(OUTCOMES)}, got {outcome!r}")
    color = _COLORS["unknown"] if outcome is None else OUTCOMES[outcome][0]
    on_top = "rollout" if outcome in (None, "goal") else "rollout_failed"
    # Successful paths are thin and pale (opaque: rerun darkens translucent lines): a hundred of them must not
    # hide the demonstrations or a failure.
    path_style = (_pale(color), 0.006) if on_top == "rollout" else (color, 0.01)
    return color, path_style, _DRAW_ORDER[on_top]


def _pale(color) -> tuple[int, int, int]:
    """``color`` mixed half with white."""
    r, g, b = (int(round(c + (255 - c) * 0.5)) for c in color[:3])
    return r, g, b


def _solid_boxes(boxes, color, stroke: float = 0.02) -> rerun.Boxes2D:
    """Boxes drawn solid: rerun draws box outlines only, so each box is filled with concentric outlines of width
    ``2 * stroke`` [m] (their corners round off by no more than ``stroke``)."""
    half = np.array([b.half_extents for b in boxes], dtype=float)
    centers = np.array([b.center for b in boxes], dtype=float)
    rings = int(np.ceil(half.min() / (1.5 * stroke)))
    # Ring i's outer edge lies i * 1.5 stroke inside the box: neighbouring rings overlap, leaving no gap.
    inset = stroke + 1.5 * stroke * np.arange(rings)
    sizes = np.maximum(half[:, None, :] - inset[None, :, None], 0.0).reshape(-1, 2)
    return rr.Boxes2D(
        half_sizes=sizes,
        centers=np.repeat(centers, rings, axis=0),
        radii=[stroke],
        colors=[color],
        draw_order=_DRAW_ORDER["map"],
    )


def open_recording(run_dir: str | os.PathLike, notebook: str, run_name: str = "", world_map=None) -> Recorder:
    """A :class:`Recorder` for ``<run_dir>/recordings/<notebook>.rrd``.

    ``run_name`` defaults to the run folder's name; the sweep runner passes ``<sweep>/<run>``. ``world_map``
    (the task's :class:`lfd.world.maps.Map`) is logged first, so the file opens alone with its map.
    """
    run_dir = Path(run_dir)
    name = run_name or run_dir.resolve().name
    return Recorder(run_dir / RECORDINGS_DIR / f"{notebook}.rrd", name, world_map)


def recording_files(run_dir: str | os.PathLike) -> list[Path]:
    """Every ``.rrd`` of a run folder, sorted by name."""
    return sorted((Path(run_dir) / RECORDINGS_DIR).glob("*.rrd"))


def restamp(src: str | os.PathLike, dst: str | os.PathLike, run_name: str) -> Path:
    """Copy the recording ``src`` to ``dst`` as a recording of the run ``run_name`` (atomically).

    Used when a run reuses the notebooks of a shared stage (demos, preprocessing) computed under another name:
    the copy gets the run's recording id, name and the layout; the data chunks are copied as they are.
    """
    reader = recording_reader(Path(src))
    chunks = [c for c in reader.stream() if not c.entity_path.startswith("/__")]
    with Recorder(dst, run_name) as rec:
        rec.stream.send_chunks(chunks)
    return Path(dst)


def recording_reader(path: Path):
    RrdReader = require("rerun.chunk").RrdReader

    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    try:
        reader = RrdReader(path)
        reader.recordings()
    except Exception as exc:  # the reader raises its own error types
        raise RecordingError(f"{path}: not a readable rerun recording ({exc})") from None
    return reader
