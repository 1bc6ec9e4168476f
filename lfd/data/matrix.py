"""The data matrix: demonstrations' channels and derived variables as rows for the GMM."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lfd.data.channels import VARIABLES, resolve_columns
from lfd.data.checks import (
    DEFAULT_VARIABLES,
    VARIABLE_SOURCES,
    PreprocessError,
    checked_demo,
    require_channels,
)
from lfd.data.demos import Demonstration


# --------------------------------------------------------------------------------------------- data matrix
@dataclass
class DataMatrix:
    """Rows of all processed demos stacked, as the GMM sees them.

    Attributes
    ----------
    X : ndarray, shape (N, D)
        One row per processed sample; columns in :attr:`columns` order (``t`` first when included).
    columns : tuple of str
        Column names (see :data:`VARIABLES`).
    demo_index : ndarray of int, shape (N,)
        Which demo (position in the input list) each row came from.
    variables : tuple of str
        The variables, in column order.
    units : tuple of str
        The unit of every column, from the demos' channels (``"mm"``, ``"mm/s"``, ``"s"``); empty when unknown.
    """

    X: np.ndarray
    columns: tuple[str, ...]
    demo_index: np.ndarray
    variables: tuple[str, ...] = field(default_factory=tuple)
    units: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        X = np.asarray(self.X)
        if X.ndim != 2:
            raise PreprocessError(f"DataMatrix: X must be 2-D (rows, columns), got shape {X.shape}")
        if len(self.columns) != X.shape[1]:
            raise PreprocessError(
                f"DataMatrix: {len(self.columns)} column names {list(self.columns)} for {X.shape[1]} columns"
            )
        if self.units and len(self.units) != X.shape[1]:
            raise PreprocessError(f"DataMatrix: {len(self.units)} units {list(self.units)} for {X.shape[1]} columns")
        if np.shape(self.demo_index) != (X.shape[0],):
            raise PreprocessError(
                f"DataMatrix: demo_index must have shape ({X.shape[0]},), got {np.shape(self.demo_index)}"
            )

    @property
    def n_demos(self) -> int:
        return int(self.demo_index.max()) + 1 if len(self.demo_index) else 0

    @property
    def n_features(self) -> int:
        return self.X.shape[1]

    def index(self, names: str | Iterable[str]) -> list[int]:
        """Column indices of variable or column names."""
        return [self.columns.index(c) for c in resolve_columns(names, self.columns)]

    def columns_of(self, variable: str) -> tuple[str, ...]:
        """Column names of one variable (or the single column named so)."""
        return tuple(resolve_columns(variable, self.columns))

    def slice(self, variable: str) -> slice:
        """Contiguous column slice of one variable; ``X[:, data.slice("position")]`` gives x, y."""
        idx = self.index(variable)
        if idx != list(range(idx[0], idx[-1] + 1)):
            raise ValueError(f"columns of {variable!r} are not contiguous in {self.columns}")
        return slice(idx[0], idx[-1] + 1)

    def demo(self, k: int) -> np.ndarray:
        """Rows of demo ``k``, shape (n_k, D)."""
        return self.X[self.demo_index == k]

    def subset(self, demos: Iterable[int]) -> DataMatrix:
        """The rows of the given demos, with ``demo_index`` renumbered 0.. in the order given."""
        demos = list(demos)
        mask = np.isin(self.demo_index, demos)
        remap = np.full(self.n_demos, -1)
        remap[demos] = np.arange(len(demos))
        return DataMatrix(self.X[mask], self.columns, remap[self.demo_index[mask]], self.variables, self.units)

    def unit_of(self) -> dict[str, str]:
        """Column name -> unit (empty when the units are unknown)."""
        return dict(zip(self.columns, self.units))


def independent_columns(X, rtol: float = 1e-9) -> list[int]:
    """Columns of X that are not an exact affine function of the ones before them.

    The paper's variables repeat information exactly: the goal delta is the goal minus the position, so a data
    matrix with both spans two fewer dimensions than it has columns. A density over such rows is degenerate in
    the repeated directions, and its log-likelihood there is set by the covariance regularisation alone (about
    +6 nats per direction with ``reg_covar=1e-6``), not by the data. Scoring on these columns removes that.

    Parameters
    ----------
    X : array-like (n, D)
    rtol : float
        A column whose least-squares residual on the kept columns (with an intercept) has an RMS below ``rtol``
        times its own standard deviation (or is constant) is dependent.

    Returns
    -------
    list of int
        Indices of the kept columns, in order.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (n, D), got shape {X.shape}")
    kept: list[int] = []
    basis = np.ones((len(X), 1))
    for j in range(X.shape[1]):  # D is at most ~10: one small least-squares problem per column
        column = X[:, j]
        scale = float(np.std(column))
        residual = column - basis @ np.linalg.lstsq(basis, column, rcond=None)[0]
        if scale > 0 and np.sqrt(np.mean(residual**2)) > rtol * scale:
            kept.append(j)
            basis = np.column_stack([basis, column])
    return kept


def _variable_columns(name: str, demo: Demonstration, s: np.ndarray) -> np.ndarray:
    """Columns of variable ``name``, read by channel name from ``s`` = [time, values] (n, 1 + c).

    Indexing ``s`` as one table, as the simulator's samples were stored before channels had names, keeps the data
    matrix's memory layout (and so EM's rounding, bit for bit) what it always was."""
    col = {n: 1 + i for i, n in enumerate(demo.names)}
    t = s[:, 0]
    if name == "t":
        return t[:, None]
    if name == "velocity":
        # Differentiated on the common time axis so that velocity = d position / dt holds for the data itself.
        return np.gradient(s[:, [col[c] for c in VARIABLE_SOURCES["velocity"]]], t, axis=0)
    if name == "heading":
        return np.unwrap(s[:, col["theta"]])[:, None]
    return s[:, [col[c] for c in VARIABLES.get(name, (name,))]]


def _variable_sources(name: str) -> tuple[str, ...]:
    """The channels variable ``name`` is read from (a channel name is its own)."""
    return VARIABLE_SOURCES.get(name, VARIABLES.get(name, (name,)))


def rate_unit(unit: str) -> str:
    """The unit of a time derivative: ``"mm"`` -> ``"mm/s"`` (``""`` stays unknown)."""
    return f"{unit}/s" if unit else ""


def variable_units(name: str, demo: Demonstration) -> tuple[str, ...]:
    """The units of variable ``name``'s columns, read from ``demo``'s channels."""
    if name == "t":
        return ("s",)
    if name == "velocity":
        return tuple(rate_unit(demo.unit(c)) for c in VARIABLE_SOURCES["velocity"])
    return tuple(demo.unit(c) for c in _variable_sources(name))


def default_variables(demo: Demonstration) -> tuple[str, ...]:
    """The variables of the data matrix when none are given: those of the paper's encoding
    (:data:`~lfd.data.preprocess.DEFAULT_VARIABLES`) whose channels ``demo`` has -- all five for the robot's
    demonstrations, ``("t", "position", "velocity")`` for a recording of x, y."""
    names = set(demo.names)
    return tuple(v for v in DEFAULT_VARIABLES if v == "t" or set(_variable_sources(v)) <= names)


def build_data_matrix(demos, variables: Sequence[str] = DEFAULT_VARIABLES, *, equal_length: bool = True) -> DataMatrix:
    """Stack processed demos into the GMM data matrix.

    Parameters
    ----------
    demos : ProcessedDemos or sequence of Demonstration
        Processed demos (see :func:`preprocess_demos`), all on the same time axis.
    variables : sequence of str
        Keys of :data:`VARIABLES` (each read from the channels it names: ``position`` is x, y; ``velocity`` the
        time derivative of x, y) or channel names of the demos (taken as recorded); ``t`` is moved first when
        included, the rest keep their order.
    equal_length : bool
        Require every demo to have the same number of samples (what the time-based GMM and demo-wise
        cross-validation assume).

    Returns
    -------
    DataMatrix
        X (N, D) with N the total number of samples.
    """
    demos = list(demos)
    if not demos:
        raise PreprocessError("build_data_matrix: no demonstrations")
    if isinstance(variables, str):
        variables = (variables,)
    variables = list(dict.fromkeys(variables))
    channels = [checked_demo(d, k) for k, d in enumerate(demos)]
    names = channels[0].names
    unknown = [v for v in variables if v not in VARIABLES and v not in names]
    if unknown:
        raise PreprocessError(
            f"unknown variable name(s) {unknown}; known: {', '.join(VARIABLES)} and the "
            f"demos' channels {', '.join(names)}"
        )
    if not variables:
        raise PreprocessError("build_data_matrix: no variables selected")
    if "t" in variables:
        variables.remove("t")
        variables.insert(0, "t")
    for v in variables:
        if v != "t":
            require_channels(channels[0], _variable_sources(v), "build_data_matrix", f"variable {v!r}")
    lengths = [len(c) for c in channels]
    if equal_length and len(set(lengths)) > 1:
        raise PreprocessError(
            f"demos have different lengths {sorted(set(lengths))}; resample them to one length first (preprocess_demos)"
        )
    blocks, index = [], []
    for k, demo in enumerate(channels):
        if demo.names != names:
            raise PreprocessError(f"demo {k}: channels {list(demo.names)} differ from demo 0's {list(names)}")
        table = np.column_stack([demo.time, demo.values])
        blocks.append(np.hstack([_variable_columns(v, demo, table) for v in variables]))
        index.append(np.full(len(demo), k))
    columns = tuple(c for v in variables for c in VARIABLES.get(v, (v,)))
    units = tuple(u for v in variables for u in variable_units(v, channels[0]))
    return DataMatrix(np.vstack(blocks), columns, np.concatenate(index), tuple(variables), units)
