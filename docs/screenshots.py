"""Screenshots of a run as a user sees it: the rerun web viewer and JupyterLab, in headless Chromium.

    make screenshots RUN=results/paper/task1-K6-s0        # = .venv/bin/python docs/screenshots.py RUN

Writes ``docs/screenshots/viewer-rollouts.png`` and ``viewer-gmr.png`` (the run's recordings in the web viewer
that ``lfd view RUN --web`` serves, on the Rollouts and GMR tabs) and ``jupyterlab.png`` (the run's executed
05_control_policy notebook in JupyterLab). It also opens every committed notebook in JupyterLab, waits for its
kernel, and reports any that JupyterLab marks as modified.

It installs nothing: it needs Chromium (Debian: ``apt-get install chromium``), which renders the viewer's WebGL
in software (SwiftShader). Chromium is driven over its DevTools protocol with ``websocket-client``, which
JupyterLab's server already depends on. Not part of ``make test``.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from lfd.viz import viewer

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "screenshots"
SIZE = (1600, 1000)
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


class Chromium:
    """One headless Chromium page, driven over the DevTools protocol."""

    def __init__(self, exe: str, size=SIZE):
        import websocket

        self.profile = tempfile.mkdtemp(prefix="lfd-chromium-")
        self.process = subprocess.Popen(
            [
                exe,
                "--headless=new",
                "--no-sandbox",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                f"--user-data-dir={self.profile}",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--no-first-run",
                "--hide-scrollbars",
                "--mute-audio",
                f"--window-size={size[0]},{size[1]}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = Path(self.profile) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self.process.poll() is not None:
                self.close()
                raise SystemExit(f"screenshots: {exe} did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as response:
            page = next(p for p in json.load(response) if p["type"] == "page")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=120, suppress_origin=True)
        self._id = 0
        self.call("Page.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1, mobile=False
        )

    def call(self, method: str, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")

    def drag(self, x0: float, x1: float, y: float, steps: int = 10) -> None:
        """Press at (x0, y), move to (x1, y), release: egui's scrubbers follow a drag (a bare click is missed)."""
        mouse = "Input.dispatchMouseEvent"
        self.call(mouse, type="mouseMoved", x=x0, y=y)
        time.sleep(0.3)
        self.call(mouse, type="mousePressed", x=x0, y=y, button="left", buttons=1, clickCount=1)
        for i in range(1, steps + 1):
            time.sleep(0.1)
            self.call(mouse, type="mouseMoved", x=x0 + (x1 - x0) * i / steps, y=y, button="left", buttons=1)
        self.call(mouse, type="mouseReleased", x=x1, y=y, button="left", buttons=0, clickCount=1)

    def png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def settled_png(self, *, at_least: float, at_most: float, every: float = 2.0, stable: int = 1) -> bytes:
        """A screenshot once ``stable`` in a row match the one before, ``every`` s apart, after ``at_least`` s.

        The page has then finished drawing: the rerun viewer shows a latency counter while data still arrives.
        """
        time.sleep(at_least)
        previous, same, deadline = self.png(), 0, time.monotonic() + at_most
        while time.monotonic() < deadline:
            time.sleep(every)
            current = self.png()
            same = same + 1 if current == previous else 0
            if same >= stable:
                return current
            previous = current
        print(
            f"screenshots: the page did not settle within {at_least + at_most:g} s; taking it as it is", file=sys.stderr
        )
        return previous

    def wait_for(self, expression: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.evaluate(expression):
                return True
            time.sleep(0.5)
        return False

    def close(self) -> None:
        if getattr(self, "ws", None) is not None:
            self.ws.close()
        if self.process.poll() is None:
            self.process.terminate()
            self.process.wait(timeout=20)
        shutil.rmtree(self.profile, ignore_errors=True)


def write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    print(f"screenshots: wrote {path.relative_to(ROOT)}")


# Where the collapsed time panel's scrubber lies in the viewer at SIZE (from a screenshot of rerun 0.41).
TIME_BAR = {"x0": 268, "x1": 1392, "y": 986}


def viewer_screenshots(browser: Chromium, run: Path, at: float = 0.3) -> None:
    """The Rollouts and GMR tabs, with the time cursor at ``at`` of the timeline (robots on their way)."""
    from lfd.viz import recording as record

    size = sum(f.stat().st_size for f in record.recording_files(run)) / 1e6
    with viewer.WebViewer(run) as web:
        browser.goto(web.url)
        # The wasm viewer loads, then ingests and draws the recordings in software, which takes a while on a
        # busy machine: wait for a picture that holds still over several seconds.
        browser.settled_png(at_least=20 + 10 * size, at_most=600, every=8, stable=2)
        x0, x1 = TIME_BAR["x0"], TIME_BAR["x1"]
        browser.drag(x0 + 2, x0 + at * (x1 - x0), TIME_BAR["y"])
        write(OUT / "viewer-rollouts.png", browser.settled_png(at_least=5, at_most=300, every=4, stable=2))
        record.blueprint("GMR").connect_grpc(record.APPLICATION_ID, url=f"rerun+http://127.0.0.1:{viewer.port}/proxy")
        write(OUT / "viewer-gmr.png", browser.settled_png(at_least=8, at_most=120, every=4, stable=1))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _lab_command(port: int, token: str, workspaces: str) -> list[str]:
    cmd = [
        str(Path(sys.executable).with_name("jupyter")),
        "lab",
        "--no-browser",
        "--ip=127.0.0.1",
        f"--port={port}",
        f"--ServerApp.root_dir={ROOT}",
        f"--IdentityProvider.token={token}",
        f"--LabApp.workspaces_dir={workspaces}",
        "--LabApp.news_url=",
        "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
    ]
    return cmd + (["--allow-root"] if os.geteuid() == 0 else [])


def _wait_for_idle_kernel(base: str, token: str, path: str, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with urllib.request.urlopen(f"{base}/api/sessions?token={token}", timeout=10) as response:
            sessions = json.load(response)
        if any(s["path"] == path and s["kernel"]["execution_state"] == "idle" for s in sessions):
            return
        time.sleep(0.5)
    raise SystemExit(f"screenshots: the kernel of {path} did not become idle in JupyterLab")


def lab_screenshots(browser: Chromium, run: Path, notebooks: Path = ROOT / "notebooks") -> list[str]:
    """The executed control notebook of ``run`` in JupyterLab; returns the notebooks in ``notebooks`` (a folder
    under the repository) that JupyterLab marks modified once their kernel is up."""
    port, token = _free_port(), secrets.token_hex(16)
    with tempfile.TemporaryDirectory(prefix="lfd-lab-") as workspaces:
        lab = subprocess.Popen(
            _lab_command(port, token, workspaces), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        try:
            base = f"http://127.0.0.1:{port}"
            deadline = time.monotonic() + 60
            while True:
                try:
                    urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2).close()
                    break
                except OSError:
                    if time.monotonic() > deadline or lab.poll() is not None:
                        raise SystemExit("screenshots: JupyterLab did not start") from None
                    time.sleep(0.5)
            dirty = []
            for nb in sorted(notebooks.resolve().glob("*.ipynb")):
                rel = nb.relative_to(ROOT).as_posix()
                browser.goto(f"{base}/lab/tree/{rel}?token={token}&reset")
                # Once its kernel is idle, JupyterLab has applied the kernel's language_info to the notebook.
                _wait_for_idle_kernel(base, token, rel)
                time.sleep(3)
                if browser.evaluate("!!document.querySelector('.jp-mod-dirty')"):
                    dirty.append(nb.name)
            rel = (run / "05_control_policy.ipynb").resolve().relative_to(ROOT)
            browser.goto(f"{base}/lab/tree/{rel}?token={token}&reset")
            browser.wait_for("document.querySelectorAll('.jp-OutputArea-output img').length > 0", timeout=60)
            # Scroll to the control plots (the figure the paper's Fig. 12 shows).
            # JupyterLab asks about news in a toast: answer it, so it does not cover the figure.
            browser.evaluate(
                "[...document.querySelectorAll('button')].find(b => b.textContent.trim() === 'No')?.click()"
            )
            for _ in range(2):  # again once the outputs above have laid themselves out
                browser.evaluate("""(() => {
                    const imgs = [...document.querySelectorAll('.jp-OutputArea-output img')];
                    const img = imgs[Math.min(1, imgs.length - 1)];
                    if (img) img.scrollIntoView({block: 'start'});
                })()""")
                time.sleep(2)
            write(OUT / "jupyterlab.png", browser.settled_png(at_least=3, at_most=30))
            return dirty
        finally:
            lab.terminate()
            try:
                lab.wait(timeout=20)
            except subprocess.TimeoutExpired:
                lab.kill()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a complete run folder, e.g. results/paper/task1-K6-s0")
    parser.add_argument("--only", choices=("viewer", "lab"), help="take only these screenshots")
    parser.add_argument(
        "--notebooks",
        type=Path,
        default=ROOT / "notebooks",
        help="folder (inside the repository) of the notebooks to check in JupyterLab",
    )
    args = parser.parse_args(argv)
    run = Path(args.run).resolve()
    if not (run / "recordings").is_dir() or not (run / "05_control_policy.ipynb").is_file():
        print(
            f"screenshots: {args.run} is not a complete run folder (recordings/ and 05_control_policy.ipynb); "
            "run a sweep first, e.g. make reproduce",
            file=sys.stderr,
        )
        return 2
    exe = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
    if exe is None:
        print(
            "screenshots: needs Chromium, which is not installed (Debian/Ubuntu: apt-get install chromium)",
            file=sys.stderr,
        )
        return 2
    try:
        import websocket  # noqa: F401  (a dependency of jupyter_server)
    except ImportError:
        print(
            "screenshots: needs the Python package websocket-client in .venv (pip install websocket-client)",
            file=sys.stderr,
        )
        return 2
    browser = Chromium(exe)
    try:
        if args.only in (None, "viewer"):
            viewer_screenshots(browser, run)
        dirty = lab_screenshots(browser, run, args.notebooks) if args.only in (None, "lab") else []
    finally:
        browser.close()
    if dirty:
        print(
            f"screenshots: JupyterLab marks these committed notebooks modified on open: {', '.join(dirty)}",
            file=sys.stderr,
        )
        return 1
    if args.only in (None, "lab"):
        print(f"screenshots: JupyterLab opened every notebook in {args.notebooks} without marking it modified")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
