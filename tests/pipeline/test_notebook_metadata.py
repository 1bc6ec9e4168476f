"""The committed notebooks are byte for byte what JupyterLab writes, so opening and saving them changes nothing.

JupyterLab copies the running kernel's ``language_info`` and kernelspec into a notebook when it connects (which
marks the notebook modified if they differ), and its server writes notebooks with ``nbformat.write``. So each
committed notebook must carry exactly what the ``lfd`` kernel reports, in nbformat's own layout.

After a change of Python or kernel, rewrite the metadata with ``.venv/bin/python
tests/pipeline/test_notebook_metadata.py``.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
FIX = "run .venv/bin/python tests/pipeline/test_notebook_metadata.py to rewrite it"


def kernel_metadata(kernel_name: str = "lfd") -> dict:
    """``kernelspec`` and ``language_info`` as JupyterLab writes them for a running ``kernel_name`` kernel."""
    from jupyter_client.manager import start_new_kernel

    km, kc = start_new_kernel(kernel_name=kernel_name)
    try:
        reply = kc.kernel_info(reply=True, timeout=60)
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    spec = km.kernel_spec
    return {
        "kernelspec": {"display_name": spec.display_name, "language": spec.language, "name": kernel_name},
        "language_info": reply["content"]["language_info"],
    }


def as_jupyter_writes(nb) -> bytes:
    """The bytes jupyter_server's contents manager writes for ``nb`` (``nbformat.write``)."""
    text = nbformat.writes(nb, version=nbformat.NO_CONVERT)
    return (text if text.endswith("\n") else text + "\n").encode("utf-8")


@pytest.fixture(scope="module")
def lfd_metadata(lfd_kernel):
    return kernel_metadata("lfd")


def test_notebooks_are_found():
    assert len(NOTEBOOKS) == 10, (
        NOTEBOOKS
    )  # 01-06 the paper, 07 LASA, 08 LASA stability, 09 new layouts, 10 incremental


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_metadata_is_the_running_kernels(path, lfd_metadata):
    nb = nbformat.read(path, as_version=nbformat.NO_CONVERT)
    for key in ("kernelspec", "language_info"):
        assert nb.metadata.get(key) == lfd_metadata[key], (
            f"{path.name}: metadata.{key} is {json.dumps(nb.metadata.get(key))}, the lfd kernel reports "
            f"{json.dumps(lfd_metadata[key])}: JupyterLab would rewrite it; {FIX}"
        )
    assert set(nb.metadata) == {"kernelspec", "language_info"}, f"{path.name}: stray metadata {set(nb.metadata)}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_file_is_in_nbformats_layout(path):
    raw = path.read_bytes()
    nb = nbformat.reads(raw.decode("utf-8"), as_version=nbformat.NO_CONVERT)
    assert raw == as_jupyter_writes(nb), f"{path.name} is not laid out as nbformat writes it; {FIX}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _request(url: str, method: str = "GET", body: dict | None = None, token: str = "") -> dict:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(
        url, data=data, method=method, headers={"Authorization": f"token {token}", "Content-Type": "application/json"}
    )
    with urllib.request.urlopen(req, timeout=30) as response:
        return json.load(response)


def test_jupyter_server_saves_the_notebooks_unchanged(tmp_path, lfd_metadata):
    """A real Jupyter server: each notebook fetched and saved back as the JupyterLab frontend does, once it has
    applied the kernel's metadata, leaves the file's bytes as they are."""
    for path in NOTEBOOKS:
        shutil.copy2(path, tmp_path / path.name)
    port, token = _free_port(), secrets.token_hex(16)
    cmd = [
        sys.executable,
        "-m",
        "jupyter_server",
        "--no-browser",
        "--ip=127.0.0.1",
        f"--port={port}",
        f"--ServerApp.root_dir={tmp_path}",
        f"--IdentityProvider.token={token}",
    ]
    if os.geteuid() == 0:
        cmd.append("--allow-root")
    server = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        base = f"http://127.0.0.1:{port}/api/contents"
        deadline = time.monotonic() + 60
        while True:
            try:
                _request(f"http://127.0.0.1:{port}/api/status", token=token)
                break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, "jupyter server did not start"
                time.sleep(0.2)
        for path in NOTEBOOKS:
            model = _request(f"{base}/{path.name}?content=1", token=token)
            content = model["content"]
            content["metadata"].update(lfd_metadata)  # what the frontend does on connecting
            for cell in content["cells"]:  # the frontend sends sources as one string
                cell["source"] = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
            _request(
                f"{base}/{path.name}", "PUT", {"type": "notebook", "format": "json", "content": content}, token=token
            )
            assert (tmp_path / path.name).read_bytes() == path.read_bytes(), f"saving changed {path.name}"
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> int:
    """Rewrite every committed notebook's kernelspec and language_info as the lfd kernel reports them."""
    metadata = kernel_metadata("lfd")
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=nbformat.NO_CONVERT)
        nb.metadata.update(metadata)
        data = as_jupyter_writes(nb)
        if data != path.read_bytes():
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_bytes(data)
            os.replace(tmp, path)
            print(f"rewrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
