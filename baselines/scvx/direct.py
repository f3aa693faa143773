"""Clarabel on cvxpy's canonicalised data of a DPP problem, updated in place.

cvxpy compiles a DPP problem once into a parametric cone program whose data are linear
in the parameter vector ``theta`` (every parameter flattened in Fortran order, in
cvxpy's column order, and a constant 1)::

    min 1/2 x'Px + q'x + d   s.t.  A x + s = b,  s in K      (Clarabel's form)

:class:`ClarabelDirect` stacks cvxpy's tensors into one sparse matrix ``M`` with
``M @ theta = [P.data (upper triangle, CSC), q, A.data (CSC), b, d]`` in the fixed
sparsity pattern of the Clarabel solver it keeps. Each solve is then one gather of
``theta``, one sparse mat-vec (restricted to the entries that depend on a parameter),
:meth:`clarabel.DefaultSolver.update` and the solve: cvxpy's per-solve chain
(``apply_parameters``, format conversions, solution inversion) is skipped; the data are
``apply_parameters``' to rounding.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.lin_ops.lin_op import CONSTANT_ID
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones
from numpy.typing import NDArray

__all__ = [
    "CLARABEL_SETTINGS",
    "CVXPY_TESTED",
    "TOLERANCE_SETTINGS",
    "ClarabelDirect",
    "DirectSolution",
]

#: The cvxpy versions whose canonicalised-data internals (``ParamConeProg``'s tensors and
#: column maps) this module reads: the range the tests run on, pinned in ``pyproject.toml``
#: (``tests/test_scvx_direct.py`` checks the two agree and the installed cvxpy is in it).
CVXPY_TESTED = ">=1.9,<1.10"

#: Clarabel settings of :class:`ClarabelDirect`; the others are Clarabel's defaults.
#: Iterative refinement is off: on the SCvx subproblem it makes a solve about 1.7x slower
#: for the same interior-point iterations and plans within 1e-7 of the same cost. A failed
#: solve is retried once with Clarabel's defaults; the tolerances are set per solve (SCvx's
#: ``solver_tolerance``).
CLARABEL_SETTINGS: dict[str, Any] = {"verbose": False, "iterative_refinement_enable": False}

_SOLVED = ("Solved", "AlmostSolved")

#: the Clarabel settings a solve's ``tolerance`` sets
TOLERANCE_SETTINGS = ("tol_feas", "tol_gap_abs", "tol_gap_rel")


def _public_value(parameter: cp.Parameter) -> NDArray[np.float64] | None:
    return parameter.value


@dataclass
class DirectSolution:
    """A solution read back from Clarabel.

    Attributes:
        x: primal solution, shape ``(num_variables,)``, in cvxpy's variable layout
            (:meth:`ClarabelDirect.columns`).
        z: dual solution of ``A x + s = b``, shape ``(num_rows,)``
            (:meth:`ClarabelDirect.rows`); for an equality these are cvxpy's dual values.
        objective: the problem's objective value, constant ``d`` included.
        status: Clarabel's status, ``"Solved"`` or ``"AlmostSolved"``.
        iterations: Clarabel's interior-point iterations.
        retried: whether the solve failed with the settings and was retried with
            Clarabel's defaults.
    """

    x: NDArray[np.float64]
    z: NDArray[np.float64]
    objective: float
    status: str
    iterations: int
    retried: bool = False


class ClarabelDirect:
    """Clarabel on the canonicalised data of a DPP ``problem``, updated in place.

    Built once, when the parameters have values (cvxpy compiles the problem here); then
    :meth:`solve` after any change of the parameter values. The variables' values are
    not written back: :meth:`columns` and :meth:`rows` give a variable's slice of ``x``
    and a constraint's slice of ``z``.

    Args:
        problem: a DPP problem whose variables have no attributes (``nonneg``, ...).
        settings: Clarabel settings overriding :data:`CLARABEL_SETTINGS`.
        values: a parameter's current value (default its cvxpy ``value``); the SCvx
            subproblem passes its :class:`~trav_env.baselines.scvx.problem.ParameterValues`.

    Raises:
        ValueError: for an unknown setting, a problem that is not DPP, a parameter without
            a value, or a variable with attributes (cvxpy replaces it by another variable:
            it has no columns of its own).
    """

    def __init__(
        self,
        problem: cp.Problem,
        settings: dict[str, Any] | None = None,
        values: Callable[[cp.Parameter], NDArray[np.float64]] | None = None,
    ) -> None:
        self._value_of = values if values is not None else _public_value
        self._values = {**CLARABEL_SETTINGS, **(settings or {})}
        self.settings = self._settings(self._values)
        if not problem.is_dpp():
            raise ValueError("ClarabelDirect needs a DPP problem")
        unset = [p.name() for p in problem.parameters() if self._value_of(p) is None]
        if unset:
            raise ValueError(f"parameters without a value: {unset}")
        data, _, _ = problem.get_problem_data(cp.CLARABEL)
        prog = data[cp.settings.PARAM_PROB]
        missing = [v.name() for v in problem.variables() if v.id not in prog.var_id_to_col]
        if missing:
            raise ValueError(f"variables with attributes are not supported: {missing}")
        self._var_col: dict[int, int] = dict(prog.var_id_to_col)
        self._con_row: dict[int, int] = {}
        row = 0
        for con in prog.constraints:
            self._con_row[con.id] = row
            row += con.size
        self._dims = data["dims"]
        self._cones = dims_to_solver_cones(self._dims)
        n, m = prog.x.size, prog.constr_size
        self.num_variables, self.num_rows = n, m
        # theta: each parameter at its column, and the constant 1
        self._theta = np.zeros(prog.total_param_size + 1)
        self._parameters: list[tuple[cp.Parameter, slice]] = []
        constant_col = -1
        for param_id, col in sorted(prog.param_id_to_col.items(), key=lambda item: item[1]):
            if param_id == CONSTANT_ID:
                constant_col = col
            else:
                size = prog.param_id_to_size[param_id]
                self._parameters.append((prog.id_to_param[param_id], slice(col, col + size)))
        self._theta[constant_col] = 1.0
        # [A | b]: the reduced tensor's rows are its structural nonzeros in CSC order
        prog.reduced_A.cache()
        a_rows, a_indptr, _ = prog.reduced_A.problem_data_index
        a_map = sp.csr_array(prog.reduced_A.reduced_mat)
        nnz_a = int(a_indptr[n])
        b_rows = a_rows[nnz_a:]
        scatter_b = sp.csr_array(
            (np.ones(b_rows.size), (b_rows, np.arange(b_rows.size))), shape=(m, b_rows.size)
        )
        self._A_pattern = (a_rows[:nnz_a].copy(), a_indptr[: n + 1].copy())  # indices, indptr
        # P: the upper triangle of cvxpy's full symmetric P
        prog.reduced_P.cache()
        p_rows, p_indptr, _ = prog.reduced_P.problem_data_index
        p_cols = np.repeat(np.arange(n), np.diff(p_indptr))
        upper = p_rows <= p_cols
        p_indptr_upper = np.concatenate([[0], np.cumsum(np.bincount(p_cols[upper], minlength=n))])
        self._P_pattern = (p_rows[upper], p_indptr_upper)
        q_map = sp.csr_array(prog.q)  # rows: q, then the offset d
        blocks = {
            "P": sp.csr_array(prog.reduced_P.reduced_mat)[upper],
            "q": q_map[:n],
            "A": -a_map[:nnz_a],  # Clarabel's A is cvxpy's -A (cvxpy: A x + b in K)
            "b": scatter_b @ a_map[nnz_a:],
        }
        self._map = sp.vstack([*blocks.values(), q_map[n:]], format="csr")  # d last
        bounds = np.cumsum([0, *(block.shape[0] for block in blocks.values())])
        self._slices = {
            name: slice(int(lo), int(hi))
            for name, lo, hi in zip(blocks, bounds[:-1], bounds[1:], strict=True)
        }
        # the entries that depend on a parameter (the others never change): an update
        # passes only those, as lists (Clarabel reads a list faster than an array)
        depends = abs(self._map) @ np.where(np.arange(self._theta.size) == constant_col, 0, 1)
        depends[-1] = 1.0  # d, for the objective value
        varying = np.flatnonzero(depends)
        self._varying_map = self._map[varying]
        self._updates: list[tuple[str, list[int], slice]] = []
        for name, block in self._slices.items():
            lo, hi = np.searchsorted(varying, [block.start, block.stop])
            if hi > lo:
                indices = (varying[lo:hi] - block.start).tolist()
                self._updates.append((name, indices, slice(int(lo), int(hi))))
        self._solver: Any = None
        self._tolerance: float | None = None  # the kept solver's, None: the settings'

    def __getstate__(self) -> dict[str, Any]:
        # Clarabel's settings, cones and solver do not pickle: the settings and cones are
        # remade from their values and dimensions, the solver at the next solve (as after
        # new_solver, which every plan starts with)
        state = {k: v for k, v in self.__dict__.items() if k not in ("settings", "_cones")}
        state["_solver"], state["_tolerance"] = None, None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.settings = self._settings(self._values)
        self._cones = dims_to_solver_cones(self._dims)

    @staticmethod
    def _settings(values: dict[str, Any]) -> Any:
        """``clarabel.DefaultSettings`` with ``values``; ValueError naming an unknown one."""
        settings = clarabel.DefaultSettings()
        for name, value in values.items():
            if not hasattr(settings, name):
                raise ValueError(f"unknown Clarabel setting {name!r}")
            setattr(settings, name, value)
        return settings

    # -- layout ---------------------------------------------------------------------------

    def columns(self, variable: cp.Variable) -> slice:
        """``variable``'s slice of the primal ``x`` (its entries in Fortran order)."""
        col = self._var_col[variable.id]
        return slice(col, col + variable.size)

    def rows(self, constraint: cp.Constraint) -> slice:
        """``constraint``'s slice of the dual ``z`` (its entries in Fortran order)."""
        row = self._con_row[constraint.id]
        return slice(row, row + constraint.size)

    # -- data -----------------------------------------------------------------------------

    def parameter_vector(self) -> NDArray[np.float64]:
        """``theta`` from the parameters' current values (one buffer, overwritten)."""
        theta = self._theta
        for parameter, columns in self._parameters:
            theta[columns] = np.asarray(self._value_of(parameter)).ravel(order="F")
        return theta

    def problem_data(
        self,
    ) -> tuple[sp.csc_array, NDArray[np.float64], float, sp.csc_array, NDArray[np.float64]]:
        """``(P, q, d, A, b)`` in Clarabel's form (``P`` its upper triangle) for the current
        parameter values, in the solver's fixed sparsity pattern."""
        data = self._map @ self.parameter_vector()
        n, m = self.num_variables, self.num_rows
        P = sp.csc_array((data[self._slices["P"]], *self._P_pattern), shape=(n, n))
        A = sp.csc_array((data[self._slices["A"]], *self._A_pattern), shape=(m, n))
        return P, data[self._slices["q"]], float(data[-1]), A, data[self._slices["b"]]

    # -- solving --------------------------------------------------------------------------

    def new_solver(self) -> None:
        """Make Clarabel's solver anew at the next solve, as on the first (the compiled data
        maps are kept). Solves that follow an update differ from a fresh solver's in the
        last bits; a caller that needs results independent of the earlier problems starts
        each sequence of solves with this."""
        self._solver, self._tolerance = None, None

    def _settings_for(self, tolerance: float | None) -> Any:
        """The settings with :data:`TOLERANCE_SETTINGS` set to ``tolerance`` (None: as they
        are)."""
        if tolerance is None:
            return self.settings
        return self._settings({**self._values, **dict.fromkeys(TOLERANCE_SETTINGS, tolerance)})

    def solve(self, tolerance: float | None = None) -> DirectSolution | None:
        """Solve for the parameters' current values; None if Clarabel reports neither
        ``Solved`` nor ``AlmostSolved``, with the settings and then with its defaults.

        Args:
            tolerance: Clarabel's feasibility and duality-gap tolerances
                (:data:`TOLERANCE_SETTINGS`) for this solve; None: the settings' (Clarabel's
                default 1e-8 unless set).
        """
        if tolerance is not None and not (np.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be a positive number, got {tolerance!r}")
        solver = self._solver
        if solver is None:
            P, q, offset, A, b = self.problem_data()
            solver = clarabel.DefaultSolver(P, q, A, b, self._cones, self._settings_for(tolerance))
            # updates are refused if presolve dropped rows: then a new solver every solve
            if solver.is_data_update_allowed():
                self._solver, self._tolerance = solver, tolerance
        else:
            data = self._varying_map @ self.parameter_vector()
            offset = float(data[-1])
            solver.update(**{name: (idx, data[rows].tolist()) for name, idx, rows in self._updates})
            if tolerance != self._tolerance:
                solver.update(settings=self._settings_for(tolerance))
                self._tolerance = tolerance
        result = solver.solve()
        retried = str(result.status) not in _SOLVED
        if retried:
            P, q, offset, A, b = self.problem_data()
            defaults = self._settings({"verbose": False})
            result = clarabel.DefaultSolver(P, q, A, b, self._cones, defaults).solve()
            if str(result.status) not in _SOLVED:
                return None
        return DirectSolution(
            # lists from Clarabel: dtype=float converts them twice as fast as inferring it
            x=np.asarray(result.x, dtype=float),
            z=np.asarray(result.z, dtype=float),
            objective=float(result.obj_val) + offset,
            status=str(result.status),
            iterations=int(result.iterations),
            retried=retried,
        )
