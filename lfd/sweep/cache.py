"""Cache keys: what a run or a shared stage depends on, hashed.

A key changes whenever anything that can change the outputs changes: the parameters, the notebooks' code cells,
the map file and the source of the ``lfd`` modules the notebooks run.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

__all__ = ["notebook_code_hash", "modules_hash", "hash_object", "SHARED_STAGE_MODULES"]

PACKAGE_DIR = Path(__file__).resolve().parent.parent
#: lfd modules whose code the shared stages (demonstrations, preprocessing) depend on; their source is part of
#: the cache key, so a change there recomputes the demos.
SHARED_STAGE_MODULES = ("io", "maps", "metrics", "sim", "demonstrate", "preprocess", "record", "notebook",
                        "figures/__init__", "figures/demos", "figures/ellipses", "figures/learning",
                        "models/__init__", "models/gmm", "models/gmr", "models/selection")
#: Modules left out of a run's code hash: they organise runs but do not change their results.
_NOT_RESULT_CODE = ("__main__.py",)


def notebook_code_hash(nb) -> str:
    """Hash of a notebook's code cells (outputs and markdown do not change results)."""
    h = hashlib.sha256()
    for cell in nb.cells:
        if cell.cell_type == "code":
            h.update(cell.source.encode())
            h.update(b"\0")
    return h.hexdigest()


def modules_hash(names: tuple[str, ...] | None) -> str:
    """Hash of lfd source files: ``names`` (module stems), or every result-producing module when None."""
    files = []
    if names is None:
        files = sorted(p for p in PACKAGE_DIR.rglob("*.py")
                       if p.name not in _NOT_RESULT_CODE and "sweep" not in p.relative_to(PACKAGE_DIR).parts)
    else:
        files = [PACKAGE_DIR / f"{n}.py" for n in names]
    files += sorted((PACKAGE_DIR / "urdf").glob("*.urdf"))
    h = hashlib.sha256()
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def hash_object(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()
