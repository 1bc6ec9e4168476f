"""Reading rerun recordings and starting the rerun viewer on a run's files (``lfd view``)."""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import numpy as np

from lfd.optional import require
from lfd.viz.recording import RECORDINGS_DIR, TIMELINE, RecordingError, recording_files, recording_reader


@dataclass(frozen=True)
class ViewInfo:
    """One view of a recording's blueprint: its class (``2D``, ``TimeSeries``, ``TextDocument``), name, origin
    and content queries (``+ /world/map/**``, ...)."""

    kind: str
    name: str
    origin: str
    contents: tuple[str, ...]


@dataclass
class RecordingContents:
    """What a set of ``.rrd`` files holds, read back with rerun's own reader.

    Attributes
    ----------
    recording_ids : set of str
        Recording ids of every recording store in the files.
    application_ids : set of str
    names : set of str
        Recording names (the ``RecordingInfo:name`` property).
    entities : dict of str to dict of str to ndarray
        Entity path (without the leading ``/``) -> timeline name -> sorted unique times; a static entity maps
        to an empty dict. Duration timelines are in seconds.
    components : dict of str to set of str
        Entity path -> component column names (e.g. ``Points2D:positions``).
    static : dict of str to dict of str to list
        Entity path -> component -> the values last logged statically (one row, as Python lists).
    views : dict of str to list of ViewInfo
        File name -> the views of the blueprint it carries (empty if it carries none).
    time_panel_timelines : set of str
        Timelines the blueprints put in the time panel.
    """

    recording_ids: set[str] = field(default_factory=set)
    application_ids: set[str] = field(default_factory=set)
    names: set[str] = field(default_factory=set)
    entities: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    components: dict[str, set[str]] = field(default_factory=dict)
    static: dict[str, dict[str, list]] = field(default_factory=dict)
    views: dict[str, list[ViewInfo]] = field(default_factory=dict)
    time_panel_timelines: set[str] = field(default_factory=set)

    def times(self, entity: str, timeline: str = TIMELINE) -> np.ndarray:
        """Times [s] at which ``entity`` was logged on ``timeline`` (empty if static or absent)."""
        return self.entities.get(entity, {}).get(timeline, np.empty(0))


def read_recording(paths) -> RecordingContents:
    """Read ``.rrd`` files (a path, a list of paths, or a run folder) back with ``rerun.chunk.RrdReader``."""
    if isinstance(paths, (str, os.PathLike)) and Path(paths).is_dir():
        paths = recording_files(paths)
    elif isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out = RecordingContents()
    for path in paths:
        path = Path(path)
        reader = recording_reader(path)
        for store in reader.recordings():
            out.recording_ids.add(store.recording_id)
            out.application_ids.add(store.application_id)
            for chunk in reader.stream(store=store):
                _read_chunk(chunk, out)
        out.views[path.name] = []
        for store in reader.blueprints():
            out.views[path.name] += _read_blueprint(reader, store, out)
    return out


def _read_chunk(chunk, out: RecordingContents) -> None:
    pa = require("pyarrow")

    entity = chunk.entity_path.lstrip("/")
    batch = chunk.to_record_batch()
    if entity == "__properties":
        if "RecordingInfo:name" in batch.schema.names:
            out.names.update(n for row in batch.column("RecordingInfo:name").to_pylist() if row for n in row)
        return
    if entity.startswith("__"):
        return
    timelines = out.entities.setdefault(entity, {})
    comps = out.components.setdefault(entity, set())
    columns = [name for name in batch.schema.names if ":" in name]
    comps.update(columns)
    if chunk.is_static:
        static = out.static.setdefault(entity, {})
        for name in columns:
            rows = [r for r in batch.column(name).to_pylist() if r is not None]
            if rows:
                static[name] = rows[-1]
    for timeline in chunk.timeline_names:
        column = batch.column(timeline)
        values = column.cast(pa.int64()).to_numpy(zero_copy_only=False).astype(float)
        if pa.types.is_duration(column.type):
            values = values * 1e-9
        old = timelines.get(timeline, np.empty(0))
        timelines[timeline] = np.unique(np.concatenate([old, values]))


def _read_blueprint(reader, store, out: RecordingContents) -> list[ViewInfo]:
    fields_of: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        comps = fields_of.setdefault(chunk.entity_path.lstrip("/"), {})
        for name in batch.schema.names:
            if ":" in name:
                rows = [r for r in batch.column(name).to_pylist() if r is not None]
                if rows:
                    comps[name] = rows[-1]
    out.time_panel_timelines.update(fields_of.get("time_panel", {}).get("TimePanelBlueprint:timeline", []))
    views = []
    for path, comps in sorted(fields_of.items()):
        if "ViewBlueprint:class_identifier" in comps:
            views.append(
                ViewInfo(
                    kind=comps["ViewBlueprint:class_identifier"][0],
                    name=(comps.get("ViewBlueprint:display_name") or [""])[0],
                    origin=(comps.get("ViewBlueprint:space_origin") or ["/"])[0],
                    contents=tuple(fields_of.get(f"{path}/ViewContents", {}).get("ViewContents:query", [])),
                )
            )
    return views


# -- the viewer ----------------------------------------------------------------------------------------------


def _viewer_executable() -> list[str]:
    # The viewer binary itself, not the ``rerun`` entry-point script: that one runs the binary as a child of
    # its own, which stopping the script would leave running.

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).with_name("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.is_file():
            return [str(exe)]
    found = shutil.which("rerun")
    if found is None:
        raise RecordingError("no rerun viewer found: install the project ('make venv') or rerun-sdk==0.41.0")
    return [found]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def viewer_command(files, *, port: int, web_port: int | None = None) -> list[str]:
    """The ``rerun`` command that opens ``files`` in a viewer of its own, listening on 127.0.0.1 only.

    ``port`` is the viewer's own gRPC port: it must be free, since a ``rerun`` that finds a viewer on its port
    hands the files to that one instead. With ``web_port``, it serves the web viewer there (HTTP) instead of
    opening a window.
    """
    cmd = _viewer_executable() + ["--bind", "127.0.0.1", "--port", str(port)]
    if web_port is not None:
        cmd += ["--serve-web", "--web-viewer-port", str(web_port)]
    return cmd + [str(f) for f in files]


def web_viewer_url(port: int, web_port: int) -> str:
    """The address of the web viewer served by :func:`viewer_command`, connected to its data."""
    return f"http://127.0.0.1:{web_port}/?url=" + quote(f"rerun+http://127.0.0.1:{port}/proxy", safe="")


def _viewer_env() -> dict[str, str]:
    # rerun logs every step at INFO, including an address of its own for the web viewer; keep its warnings.
    return {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}


class WebViewer:
    """The rerun web viewer serving a run's recordings on 127.0.0.1 (a context manager; stops it on exit).

    Attributes
    ----------
    url : str
        Open this in a browser on the same machine.
    process : subprocess.Popen
    """

    def __init__(self, run_dir: str | os.PathLike, *, startup_timeout: float = 30.0):
        files = _run_files(run_dir)
        self.port, self.web_port = _free_port(), _free_port()
        self.url = web_viewer_url(self.port, self.web_port)
        self.process = subprocess.Popen(
            viewer_command(files, port=self.port, web_port=self.web_port), env=_viewer_env()
        )
        deadline = time.monotonic() + startup_timeout
        while not _listening(self.web_port):
            if self.process.poll() is not None:
                raise RecordingError(
                    f"the rerun web viewer exited with code {self.process.returncode} before serving {run_dir}"
                )
            if time.monotonic() > deadline:
                self.close()
                raise RecordingError(
                    f"the rerun web viewer did not serve on port {self.web_port} within {startup_timeout:g} s"
                )
            time.sleep(0.1)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _run_files(run_dir) -> list[Path]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordingError(f"{run_dir}: no such run folder")
    files = recording_files(run_dir)
    if not files:
        raise RecordingError(f"{run_dir}: no recordings in {run_dir / RECORDINGS_DIR}")
    return files


def _require_display() -> None:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RecordingError(
            "no display for the viewer window (DISPLAY and WAYLAND_DISPLAY are unset): run "
            "'lfd view RUN --web' and open the address it prints in a browser"
        )


def view(run_dir: str | os.PathLike, *, web: bool = False, dry_run: bool = False) -> int:
    """Open every recording of a run folder in a rerun viewer of its own (never one already running).

    They share one recording id, so the viewer shows them as one recording. The viewer listens on 127.0.0.1
    only, on a free port. With ``web``, the web viewer is served instead and its address printed; it runs until
    interrupted. With ``dry_run`` the command is printed instead. Returns the viewer's exit code.
    """
    files = _run_files(run_dir)
    if dry_run:
        port = _free_port()
        print(" ".join(viewer_command(files, port=port, web_port=_free_port() if web else None)))
        return 0
    if web:
        with WebViewer(run_dir) as viewer:
            print(f"lfd view: the web viewer of {run_dir} is at {viewer.url} (Ctrl-C stops it)", flush=True)
            return viewer.process.wait()
    _require_display()
    return subprocess.call(viewer_command(files, port=_free_port()), env=_viewer_env())
