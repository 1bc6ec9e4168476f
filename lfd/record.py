"""Rerun recordings of a run: map, demonstrations, GMM, GMR tube, controls and closed-loop rollouts.

The only module that imports ``rerun`` (pinned: ``rerun-sdk==0.41.0``; a viewer reads recordings of its own and
the previous minor version only, so open them with the ``rerun`` of this environment, ``lfd view``).

Every notebook of a run writes its own ``<run_dir>/recordings/<notebook>.rrd``; all of them carry the same
recording id, derived deterministically from the run's name (:func:`recording_id`), so the viewer merges them
into one recording when they are opened together. Each file is written to a temporary name and renamed when the
:class:`Recorder` closes, so a crashed notebook never leaves a half-written recording behind.

Entity tree (2-D world in metres, ROS frame: x forward/right on the map, y up)::

    world/map/{arena, obstacles, goal, start_region}
    world/demos/{raw, processed}/<i>          line strips of each demonstration
    world/gmm/components/<k>                  1-sigma and 2-sigma covariance outlines (sampled, they rotate)
    world/gmr/{mean, tube}                    GMR mean path and its 2-sigma outlines; world/gmr/now on "time"
    controls/{computed, recorded}/{v, omega}  scalars on the "time" timeline [s]
    world/rollouts/<group>/<i>/{pose, path}   robot position and heading on "time"; the whole path, static

Times are logged on the timeline ``time`` as durations in seconds (the demo's or rollout's own clock).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr

from lfd.figures.ellipses import ellipse_outlines

__all__ = ["APPLICATION_ID", "TIMELINE", "RecordingError", "recording_id", "Recorder", "open_recording",
           "recording_files", "restamp", "read_recording", "RecordingContents", "view"]

APPLICATION_ID = "lfd"
TIMELINE = "time"
RECORDINGS_DIR = "recordings"
# Fixed namespace so the same run name always maps to the same recording id, on any machine.
_NAMESPACE = uuid.UUID("5f0c1d2e-8a3b-4c6d-9e7f-0a1b2c3d4e5f")

_COLORS = {
    "obstacle": (90, 90, 90), "arena": (40, 40, 40), "goal": (220, 40, 40), "start": (60, 160, 60),
    "raw": (150, 150, 150), "processed": (30, 110, 200), "gmm": (240, 140, 20), "gmr": (200, 20, 120),
    "tube": (200, 20, 120, 110), "success": (20, 150, 60), "failure": (210, 40, 40),
}


class RecordingError(ValueError):
    """A run folder without recordings, or a recording file that cannot be read."""


def recording_id(run_name: str) -> str:
    """The recording id of a run: a UUID derived from its name, the same in every notebook and process."""
    if not run_name:
        raise ValueError("a recording needs a non-empty run name")
    return str(uuid.uuid5(_NAMESPACE, str(run_name)))


class Recorder:
    """Writes one ``.rrd`` file of a run (a context manager).

    Parameters
    ----------
    path : path
        The ``.rrd`` file to write; it appears only when the recorder closes without error.
    run_name : str
        Name of the run; gives the recording id shared by every file of the run.
    """

    def __init__(self, path: str | os.PathLike, run_name: str):
        self.path = Path(path)
        self.run_name = str(run_name)
        self.recording_id = recording_id(self.run_name)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        # No recording properties: they hold the wall-clock start time, which would make files differ per run.
        self.stream = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id, send_properties=False)
        self.stream.set_log_time_enabled(False)
        self.stream.set_log_tick_enabled(False)
        self.stream.save(self._tmp)
        self._closed = False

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

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep=exc_type is None)

    # -- logging helpers -------------------------------------------------------------------------------------
    def _series(self, entity: str, t: np.ndarray, archetype_columns) -> None:
        t = np.asarray(t, dtype=float)
        self.stream.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=archetype_columns)

    def log_map(self, m) -> None:
        """The arena outline, obstacles, goal and start region of a :class:`lfd.maps.Map` (static)."""
        w, h = m.arena_size
        self.stream.log("world/map/arena", rr.LineStrips2D([[[0, 0], [w, 0], [w, h], [0, h], [0, 0]]],
                                                            colors=[_COLORS["arena"]]), static=True)
        if m.boxes:
            mins = [[b.xmin, b.ymin] for b in m.boxes]
            sizes = [[b.xmax - b.xmin, b.ymax - b.ymin] for b in m.boxes]
            self.stream.log("world/map/obstacles", rr.Boxes2D(mins=mins, sizes=sizes, colors=[_COLORS["obstacle"]],
                                                              labels=[f"obstacle {i}" for i in range(len(mins))]),
                            static=True)
        self.stream.log("world/map/goal", rr.Points2D([np.asarray(m.goal, float)], radii=[m.goal_tolerance],
                                                      colors=[_COLORS["goal"]], labels=["goal"]), static=True)
        sr = m.start_region
        self.stream.log("world/map/start_region", rr.Boxes2D(mins=[[sr.xmin, sr.ymin]],
                                                             sizes=[[sr.xmax - sr.xmin, sr.ymax - sr.ymin]],
                                                             colors=[_COLORS["start"]], labels=["start region"]),
                        static=True)

    def log_moving_obstacle(self, t: np.ndarray, boxes) -> None:
        """Footprints of the moving obstacle (``lfd.maps.Box`` per time ``t`` (n,) [s])."""
        mins = np.array([[b.xmin, b.ymin] for b in boxes], dtype=float)
        sizes = np.array([[b.xmax - b.xmin, b.ymax - b.ymin] for b in boxes], dtype=float)
        self._series("world/map/moving_obstacle", t, rr.Boxes2D.columns(half_sizes=sizes / 2,
                                                                         centers=mins + sizes / 2))

    def log_demos(self, demos, kind: str = "raw") -> None:
        """Each demonstration's path as a static line strip under ``world/demos/<kind>/<i>``.

        Parameters
        ----------
        demos : sequence of lfd.io.Demo or of ndarray (n, 2)
            Demonstrations (their x, y columns are used) or plain paths [m].
        kind : {"raw", "processed"}
        """
        if kind not in ("raw", "processed"):
            raise ValueError(f"demo kind must be 'raw' or 'processed', got {kind!r}")
        for i, d in enumerate(demos):
            xy = np.column_stack([d["x"], d["y"]]) if hasattr(d, "samples") else np.asarray(d, float)[:, :2]
            self.stream.log(f"world/demos/{kind}/{i}", rr.LineStrips2D([xy], colors=[_COLORS[kind]],
                                                                        radii=[0.01 if kind == "raw" else 0.015]),
                            static=True)

    def log_demo_timeseries(self, demo, index: int, kind: str = "processed") -> None:
        """The demo's position over its own time, ``world/demos/<kind>/<i>/now`` on the time timeline."""
        t = np.asarray(demo["t"], float)
        xy = np.column_stack([demo["x"], demo["y"]])
        self._series(f"world/demos/{kind}/{index}/now", t, rr.Points2D.columns(positions=xy))

    def log_gmm(self, means: np.ndarray, covariances: np.ndarray, weights: np.ndarray | None = None,
                n_sigmas: tuple[float, ...] = (1.0, 2.0)) -> None:
        """GMM components projected on (x, y): outlines at each of ``n_sigmas`` under world/gmm/components/<k>.

        Parameters
        ----------
        means : ndarray, shape (k, 2)
            Component means [m] in the plane.
        covariances : ndarray, shape (k, 2, 2)
            Their (x, y) covariance blocks [m^2].
        weights : ndarray, shape (k,), optional
            Priors, shown as labels.
        """
        means = np.atleast_2d(np.asarray(means, float))
        outlines = [ellipse_outlines(means, covariances, s) for s in n_sigmas]
        for k in range(len(means)):
            label = f"component {k}" + (f" (prior {weights[k]:.2f})" if weights is not None else "")
            self.stream.log(f"world/gmm/components/{k}",
                            rr.LineStrips2D([o[k] for o in outlines], colors=[_COLORS["gmm"]], radii=[0.008],
                                            labels=[label] * len(outlines)), static=True)
        self.stream.log("world/gmm/centers", rr.Points2D(means, colors=[_COLORS["gmm"]], radii=[0.03]), static=True)

    def log_gmr(self, t: np.ndarray, mean: np.ndarray, covariance: np.ndarray, n_sigma: float = 2.0,
                n_outlines: int = 25) -> None:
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
        self.stream.log("world/gmr/mean", rr.LineStrips2D([mean], colors=[_COLORS["gmr"]], radii=[0.015]),
                        static=True)
        pick = np.unique(np.linspace(0, len(t) - 1, min(n_outlines, len(t))).round().astype(int))
        outlines = ellipse_outlines(mean[pick], covariance[pick], n_sigma)
        self.stream.log("world/gmr/tube", rr.LineStrips2D(list(outlines), colors=[_COLORS["tube"]],
                                                          radii=[0.006]), static=True)
        self._series("world/gmr/now", t, rr.Points2D.columns(positions=mean))
        every = ellipse_outlines(mean, covariance, n_sigma, n_points=32)
        self._series("world/gmr/now/tube", t, rr.LineStrips2D.columns(strips=list(every)))

    def log_controls(self, t: np.ndarray, v: np.ndarray, omega: np.ndarray, kind: str = "computed") -> None:
        """Linear v [m/s] and angular omega [rad/s] commands at times t (n,) [s], ``controls/<kind>/{v,omega}``."""
        if kind not in ("computed", "recorded"):
            raise ValueError(f"control kind must be 'computed' or 'recorded', got {kind!r}")
        t = np.asarray(t, float)
        for name, values in (("v", v), ("omega", omega)):
            values = np.asarray(values, float)
            if values.shape != t.shape:
                raise ValueError(f"controls {name}: shape {values.shape} does not match times {t.shape}")
            self._series(f"controls/{kind}/{name}", t, rr.Scalars.columns(scalars=values))

    def log_rollout(self, group: str, index: int, t: np.ndarray, poses: np.ndarray,
                    success: bool | None = None) -> None:
        """One closed-loop rollout: ``world/rollouts/<group>/<index>/pose`` over time and its static path.

        Parameters
        ----------
        group : str
            E.g. ``"static/demo"`` or ``"moving/wide"`` (condition and start region); may contain ``/``.
        t : ndarray, shape (n,)
            Rollout times [s].
        poses : ndarray, shape (n, 3)
            x [m], y [m], theta [rad].
        success : bool, optional
            Colours the path green (reached the goal) or red.
        """
        t = np.asarray(t, float)
        poses = np.asarray(poses, float)
        base = f"world/rollouts/{group}/{index}"
        color = _COLORS["raw"] if success is None else _COLORS["success" if success else "failure"]
        self.stream.log(f"{base}/path", rr.LineStrips2D([poses[:, :2]], colors=[color], radii=[0.01]), static=True)
        heading = 0.25 * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        self._series(f"{base}/pose", t, rr.Points2D.columns(positions=poses[:, :2]))
        self._series(f"{base}/heading", t, rr.Arrows2D.columns(origins=poses[:, :2], vectors=heading))


def open_recording(run_dir: str | os.PathLike, notebook: str, run_name: str = "") -> Recorder:
    """A :class:`Recorder` for ``<run_dir>/recordings/<notebook>.rrd``.

    ``run_name`` defaults to the run folder's name; the sweep runner passes ``<sweep>/<run>``.
    """
    run_dir = Path(run_dir)
    name = run_name or run_dir.resolve().name
    return Recorder(run_dir / RECORDINGS_DIR / f"{notebook}.rrd", name)


def recording_files(run_dir: str | os.PathLike) -> list[Path]:
    """Every ``.rrd`` of a run folder, sorted by name."""
    return sorted((Path(run_dir) / RECORDINGS_DIR).glob("*.rrd"))


def restamp(src: str | os.PathLike, dst: str | os.PathLike, run_name: str) -> Path:
    """Copy the recording ``src`` to ``dst`` under the recording id of ``run_name`` (atomically).

    Used when a run reuses the notebooks of a shared stage (demos, preprocessing) computed under another name.
    """
    from rerun.chunk import RrdReader

    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
    os.close(fd)
    try:
        RrdReader(src).stream().write_rrd(tmp, application_id=APPLICATION_ID, recording_id=recording_id(run_name))
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return dst


@dataclass
class RecordingContents:
    """What a set of ``.rrd`` files holds, read back with rerun's own reader.

    Attributes
    ----------
    recording_ids : set of str
        Recording ids of every recording store in the files.
    application_ids : set of str
    entities : dict of str to dict of str to ndarray
        Entity path (without the leading ``/``) -> timeline name -> sorted unique times; a static entity maps
        to an empty dict. Duration timelines are in seconds.
    components : dict of str to set of str
        Entity path -> component column names (e.g. ``Points2D:positions``).
    """

    recording_ids: set[str] = field(default_factory=set)
    application_ids: set[str] = field(default_factory=set)
    entities: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    components: dict[str, set[str]] = field(default_factory=dict)

    def times(self, entity: str, timeline: str = TIMELINE) -> np.ndarray:
        """Times [s] at which ``entity`` was logged on ``timeline`` (empty if static or absent)."""
        return self.entities.get(entity, {}).get(timeline, np.empty(0))


def read_recording(paths) -> RecordingContents:
    """Read ``.rrd`` files (a path, a list of paths, or a run folder) back with ``rerun.chunk.RrdReader``."""
    from rerun.chunk import RrdReader
    import pyarrow as pa

    if isinstance(paths, (str, os.PathLike)) and Path(paths).is_dir():
        paths = recording_files(paths)
    elif isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out = RecordingContents()
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise RecordingError(f"{path}: no such recording")
        try:
            reader = RrdReader(path)
            stores = reader.recordings()
        except Exception as exc:  # the reader raises its own error types
            raise RecordingError(f"{path}: not a readable rerun recording ({exc})") from None
        for store in stores:
            out.recording_ids.add(store.recording_id)
            out.application_ids.add(store.application_id)
            for chunk in reader.stream(store=store):
                entity = chunk.entity_path.lstrip("/")
                if entity.startswith("__"):
                    continue
                batch = chunk.to_record_batch()
                timelines = out.entities.setdefault(entity, {})
                comps = out.components.setdefault(entity, set())
                for name in batch.schema.names:
                    if ":" in name:
                        comps.add(name)
                for timeline in chunk.timeline_names:
                    column = batch.column(timeline)
                    if pa.types.is_duration(column.type):
                        values = column.cast(pa.int64()).to_numpy(zero_copy_only=False) * 1e-9
                    else:
                        values = column.cast(pa.int64()).to_numpy(zero_copy_only=False).astype(float)
                    old = timelines.get(timeline, np.empty(0))
                    timelines[timeline] = np.unique(np.concatenate([old, values]))
    return out


def _viewer_command() -> list[str]:
    exe = Path(sys.executable).with_name("rerun")
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("rerun")
    return [found] if found else [sys.executable, "-m", "rerun"]


def view(run_dir: str | os.PathLike, *, dry_run: bool = False) -> int:
    """Open every recording of a run folder in the rerun viewer of this environment.

    They share one recording id, so the viewer shows them as one recording. With ``dry_run`` the command is
    printed instead. Returns the viewer's exit code.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordingError(f"{run_dir}: no such run folder")
    files = recording_files(run_dir)
    if not files:
        raise RecordingError(f"{run_dir}: no recordings in {run_dir / RECORDINGS_DIR}")
    cmd = _viewer_command() + [str(f) for f in files]
    if dry_run:
        print(" ".join(cmd))
        return 0
    return subprocess.call(cmd)
