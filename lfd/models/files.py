"""Any of lfd's model files by its schema: :func:`load_model`.

Each model class reads and checks its own files (``load``); this module only reads a file's ``__schema__`` entry
and hands the file to the class that wrote it:

=======================  ===================================================
schema                   class
=======================  ===================================================
``lfd.mixture/1``        :class:`lfd.models.mixture.Mixture` (``lfd fit``)
``lfd.stable/1``         :class:`lfd.models.stable.StableDS` (SEDS, LPV-DS)
``lfd.clfdm/1``          :class:`lfd.models.clf.CLFDM`
``lfd.tpmixture/1``      :class:`lfd.models.tpgmm.TaskParameterizedMixture`
=======================  ===================================================
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from lfd.io import LfdFileError
from lfd.models.clf import CLFDM, CLFDM_SCHEMA
from lfd.models.mixture import MIXTURE_SCHEMA, Mixture
from lfd.models.stable import STABLE_SCHEMA, StableDS
from lfd.models.tpgmm import TPMIXTURE_SCHEMA, TaskParameterizedMixture

__all__ = ["MODEL_CLASSES", "Model", "load_model", "model_schema"]

#: What :func:`load_model` returns.
Model = Mixture | StableDS | CLFDM | TaskParameterizedMixture

#: Schema -> the class whose ``load`` reads it.
MODEL_CLASSES: dict[str, type[Model]] = {
    MIXTURE_SCHEMA: Mixture,
    STABLE_SCHEMA: StableDS,
    CLFDM_SCHEMA: CLFDM,
    TPMIXTURE_SCHEMA: TaskParameterizedMixture,
}


def model_schema(path: str | os.PathLike) -> str:
    """The schema string of an lfd ``.npz`` file (its ``__schema__`` entry), read without pickle and without
    loading the other arrays.

    Raises
    ------
    LfdFileError
        No such file, a folder, not an ``.npz`` (zip) archive, no schema entry or one that is not a string.
    """
    path = Path(path)
    if path.is_dir():
        raise LfdFileError(f"{path}: is a folder, not a model file (.npz)")
    if not path.is_file():
        raise LfdFileError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        raise LfdFileError(f"{path}: not a model file (.npz): not a zip archive")
    try:
        with np.load(path, allow_pickle=False) as npz:
            if "__schema__" not in npz.files:
                raise LfdFileError(f"{path}: no schema field; not a file lfd wrote ({_known()})")
            schema = npz["__schema__"]
    except LfdFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise LfdFileError(f"{path}: not a readable .npz file ({first})") from None
    if schema.shape != () or schema.dtype.kind not in "US":
        raise LfdFileError(f"{path}: the schema field is not one string")
    return str(schema)


def load_model(path: str | os.PathLike) -> Model:
    """The model in ``path``, of the class its schema names (module docstring), read by that class's ``load``
    (which checks every field, and a stable model's guarantee).

    Raises
    ------
    LfdFileError
        One line naming the file: anything :func:`model_schema` refuses, a schema that is not a model's (the
        message lists the model schemas), or what the class's ``load`` refuses.
    """
    schema = model_schema(path)
    cls = MODEL_CLASSES.get(schema)
    if cls is None:
        raise LfdFileError(f"{path}: schema {schema!r} is not a model's; model files have {_known()}")
    return cls.load(path)


def _known() -> str:
    return "schema " + ", ".join(repr(s) for s in MODEL_CLASSES)
