"""Guided projection (Tang, Sun, Gomes, Wallner, Pottmann 2014), the solver of Kilian et al. 2017.

Variables live in named blocks of one flat vector ``X`` (:class:`Variables`). A *constraint family*
(:class:`Constraint`) is a vectorized function ``X -> (phi, J)`` returning, for all its elements at
once, the residual vector ``phi(X)`` (``phi = 0`` is wanted) and its sparse Jacobian ``J``; families
should be at most quadratic in ``X`` (introduce auxiliary variables otherwise), so that the
linearization is good. An *energy* (:class:`Energy`) is a set of linear rows ``K X = s`` that guides
the iteration (fairness, or the target functional, Equ. (16), with IRLS weights rebuilt every
iteration, Equ. (15)).

One step, from ``X_n``: every family is linearized, ``H = J(X_n)``, ``r = J(X_n) X_n - phi(X_n)``,
and ``X_{n+1}`` solves

    (Hᵀ W H + Σ_e w_e K_eᵀ K_e + ε² I) X = Hᵀ W r + Σ_e w_e K_eᵀ s_e + ε² X_n,

the normal equations of  Σ_c w_c |H_c X - r_c|² + Σ_e w_e |K_e X - s_e|² + ε² |X - X_n|².
``W`` is block diagonal with the weight ``w_c`` of family ``c`` on its rows.

Scaling and weights
-------------------
The solver does **not** rescale anything: a family's contribution to the least-squares objective is
``w_c · Σ_i phi_i²``. Write each family in a natural scale (dimensionless, or divided by a
characteristic length / force / stress so that its residuals are O(1) when badly violated), then
weights compare families directly: doubling ``w_c`` doubles that family's pull against the others,
and the energy's weight (the paper's "target functional" weight, Fig. 13: 1e-8 ... 1e-2) says how
strongly the energy guides the path relative to the constraints. A weight may be a callable of the
iteration index ``k`` (0 for the first step), e.g. to decrease a fairness weight. The damping
``ε²|X - X_n|²`` (ε = 1e-3, as in the public implementations) keeps the system positive definite
and the steps short; it acts on raw variable units, so variables should be O(1) too.

Stopping rule: stop when every constraint family's RMS residual ``sqrt(mean(phi²))`` is below
``tol`` *and* the step ``|X_{n+1} - X_n|`` is below ``step_tol·(1 + |X_{n+1}|)``; or after
``max_iter`` steps; or when ``callback`` returns ``False``. ``GPResult.history`` holds the RMS
residual per family per iteration (index 0 = initial), the form of the paper's Fig. 13; energies
are recorded too, under their own names, as the RMS of ``K X - s``.

The linear solves go through :mod:`nodes.solver.linalg` (CHOLMOD with symbolic analysis reused
across iterations, or scipy's SuperLU in symmetric mode; never ``spsolve``).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .linalg import Backend, make_backend

__all__ = [
    "Constraint",
    "Energy",
    "GPResult",
    "NormalEquations",
    "Variables",
    "check_jacobian",
    "coo_jacobian",
    "solve",
]


class Variables:
    """Named blocks of one flat float64 vector ``X``.

    ``add(name, init)`` appends a block (``init`` of any shape, flattened in C order) and returns its
    slice; ``unpack(X, name)`` gives a view of ``X[slice]`` reshaped to the shape of ``init``.
    """

    def __init__(self) -> None:
        self._slices: dict[str, slice] = {}
        self._shapes: dict[str, tuple] = {}
        self._init: list[np.ndarray] = []
        self.size = 0

    def add(self, name: str, init) -> slice:
        if name in self._slices:
            raise ValueError(f"variable block {name!r} already exists")
        a = np.array(init, dtype=np.float64)
        s = slice(self.size, self.size + a.size)
        self._slices[name] = s
        self._shapes[name] = a.shape
        self._init.append(a.ravel().copy())
        self.size += a.size
        return s

    def __getitem__(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise KeyError(f"unknown variable block {name!r}; blocks: {list(self._slices)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._slices

    @property
    def names(self) -> list[str]:
        return list(self._slices)

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate(self._init) if self._init else np.zeros(0)

    def shape(self, name: str) -> tuple:
        return self._shapes[name]

    def indices(self, name: str) -> np.ndarray:
        """Global indices of the block, reshaped like its init (handy for building Jacobians)."""
        s = self[name]
        return np.arange(s.start, s.stop).reshape(self._shapes[name])

    def unpack(self, X: np.ndarray, name: str) -> np.ndarray:
        return X[self[name]].reshape(self._shapes[name])


Weight = "float | Callable[[int], float]"


def _weight(w, k: int) -> float:
    v = float(w(k)) if callable(w) else float(w)
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"weights must be finite and >= 0, got {v}")
    return v


@dataclass
class Constraint:
    """A family ``phi(X) = 0``; ``fn(X) -> (phi (m,), J (m, N) sparse)``; ``weight`` (or ``k -> weight``)
    multiplies the family's squared residual in the least-squares step."""

    name: str
    fn: Callable[[np.ndarray], tuple[np.ndarray, sp.spmatrix]]
    weight: float | Callable[[int], float] = 1.0


@dataclass
class Energy:
    """Linear rows ``K X = s``; ``fn(X, k) -> (K (p, N), s (p,))`` may rebuild them every iteration ``k``
    (IRLS reweighting); ``weight`` multiplies ``|K X - s|²``. ``fn`` may instead return a
    :class:`NormalEquations` (KᵀK, Kᵀs) it assembled itself."""

    name: str
    fn: Callable[[np.ndarray, int], tuple[sp.spmatrix, np.ndarray]]
    weight: float | Callable[[int], float] = 1.0


@dataclass
class NormalEquations:
    """What an :class:`Energy` ``fn`` may return instead of ``(K, s)`` when it can assemble its normal
    equations faster itself: ``KtK`` = KᵀK (N, N), ``Kts`` = Kᵀs (N,), and, for the history,
    ``sq`` = |K X - s|² at the X it was built from and ``rows`` = the number of rows of K."""

    KtK: sp.spmatrix
    Kts: np.ndarray
    sq: float = 0.0
    rows: int = 1


def _energy_terms(e: Energy, X: np.ndarray, k: int, N: int):
    out = e.fn(X, k)
    if isinstance(out, NormalEquations):
        KtK = sp.csr_matrix(out.KtK)
        if KtK.shape != (N, N):
            raise ValueError(f"energy {e.name!r}: KtK shape {KtK.shape} != ({N}, {N})")
        rms = float(np.sqrt(max(out.sq, 0.0) / max(out.rows, 1)))
        return KtK, np.asarray(out.Kts, dtype=np.float64).ravel(), rms
    K, s = out
    K = sp.csr_matrix(K, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64).ravel()
    if K.shape != (s.size, N):
        raise ValueError(f"energy {e.name!r}: K shape {K.shape} != ({s.size}, {N})")
    Kt = K.T.tocsr()
    return (Kt @ K).tocsr(), Kt @ s, _rms(K @ X - s)


@dataclass
class GPResult:
    X: np.ndarray
    iterations: int
    converged: bool
    reason: str
    history: dict[str, list[float]]
    time_s: float
    rms: dict[str, float]
    backend: str = ""
    step_history: list[float] = field(default_factory=list)
    n_analyze: int = 0
    cpu_s: float = 0.0  # process CPU time of the run (with one BLAS thread ~ wall time on an idle machine)


def _sum_plus_diag(terms: list, eps2: float, I: sp.csr_matrix, cache: dict | None = None) -> sp.csr_matrix:
    """Σ terms + ε² I. A single term whose pattern holds the whole diagonal (the usual case of an energy
    assembled on a fixed pattern) gets ε² added in place (the terms are fresh products, not user data).
    ``cache`` keeps the diagonal positions while the term keeps its sparsity pattern."""
    if len(terms) == 1:
        M = sp.csr_matrix(terms[0])
        n = M.shape[0]
        if (cache is not None and "pos" in cache and np.array_equal(cache["indptr"], M.indptr)
                and np.array_equal(cache["indices"], M.indices)):
            M.data[cache["pos"]] += eps2
            return M
        if M.has_canonical_format:
            rows = np.repeat(np.arange(n), np.diff(M.indptr))
            pos = np.flatnonzero(M.indices == rows)
            if pos.size == n:
                if cache is not None:
                    cache.update(indices=M.indices.copy(), indptr=M.indptr.copy(), pos=pos)
                M.data[pos] += eps2
                return M
    A = I.copy()
    for T in terms:
        A = A + T
    return A


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else 0.0


def _eval(c: Constraint, X: np.ndarray, N: int):
    phi, J = c.fn(X)
    phi = np.asarray(phi, dtype=np.float64).ravel()
    J = sp.csr_matrix(J, dtype=np.float64)
    if J.shape != (phi.size, N):
        raise ValueError(f"constraint {c.name!r}: Jacobian shape {J.shape} != ({phi.size}, {N})")
    return phi, J


def solve(variables: Variables, constraints: list[Constraint], energies=(), *, X0=None, max_iter: int = 50,
          tol: float = 1e-8, step_tol: float = 1e-10, eps: float = 1e-3, backend="auto", callback=None,
          progress=None) -> GPResult:
    """Run guided projection (module docstring). Returns a :class:`GPResult`."""
    t0 = time.perf_counter()
    c0 = time.process_time()
    N = variables.size
    X = np.array(variables.x0 if X0 is None else X0, dtype=np.float64).ravel().copy()
    if X.size != N:
        raise ValueError(f"X0 has {X.size} entries, variables have {N}")
    names = [c.name for c in constraints] + [e.name for e in energies]
    if len(set(names)) != len(names):
        raise ValueError(f"family names must be unique: {names}")
    be: Backend = make_backend(backend)
    eps2 = float(eps) ** 2
    I = sp.identity(N, format="csr") * eps2

    history: dict[str, list[float]] = {n: [] for n in names}
    evals = [_eval(c, X, N) for c in constraints]
    for c, (phi, _) in zip(constraints, evals):
        history[c.name].append(_rms(phi))
    energy_terms = [None] * len(energies)
    for i, e in enumerate(energies):
        KtK, Kts, r = _energy_terms(e, X, 0, N)
        energy_terms[i] = (KtK, Kts)
        history[e.name].append(r)

    steps: list[float] = []
    diag_cache: dict = {}
    reason, converged, k = "max_iter", False, 0
    if callback is not None and callback(0, X, history) is False:
        reason = "callback"
        max_iter = 0
    for k in range(1, max_iter + 1):
        terms = []
        b = eps2 * X
        for c, (phi, J) in zip(constraints, evals):
            w = _weight(c.weight, k - 1)
            if w == 0.0 or phi.size == 0:
                continue
            r = J @ X - phi
            Jt = J.T.tocsr()
            terms.append(w * (Jt @ J))
            b = b + w * (Jt @ r)
        for e, (KtK, Kts) in zip(energies, energy_terms):
            w = _weight(e.weight, k - 1)
            if w == 0.0:
                continue
            terms.append(w * KtK)
            b = b + w * Kts
        A = _sum_plus_diag(terms, eps2, I, diag_cache)
        # A is symmetric: the transpose of its CSR form is the CSC form, without a conversion
        be.factorize(sp.csr_matrix(A).T)
        Xn = be.solve(b)
        if not np.all(np.isfinite(Xn)):
            raise FloatingPointError(f"guided projection: non-finite iterate at step {k}")
        step = float(np.linalg.norm(Xn - X))
        steps.append(step)
        X = Xn
        evals = [_eval(c, X, N) for c in constraints]
        rms_now = {}
        for c, (phi, _) in zip(constraints, evals):
            rms_now[c.name] = _rms(phi)
            history[c.name].append(rms_now[c.name])
        for i, e in enumerate(energies):
            KtK, Kts, r = _energy_terms(e, X, k, N)
            energy_terms[i] = (KtK, Kts)
            rms_now[e.name] = r
            history[e.name].append(r)
        if progress is not None:
            progress(k, {"rms": rms_now, "step": step, "time_s": time.perf_counter() - t0})
        if (all(rms_now[c.name] < tol for c in constraints)
                and step < step_tol * (1.0 + float(np.linalg.norm(X)))):
            reason, converged = "converged", True
            break
        if callback is not None and callback(k, X, history) is False:
            reason = "callback"
            break
    rms = {n: h[-1] for n, h in history.items()}
    return GPResult(X=X, iterations=k, converged=converged, reason=reason, history=history,
                    time_s=time.perf_counter() - t0, rms=rms, backend=be.name, step_history=steps,
                    n_analyze=be.n_analyze, cpu_s=time.process_time() - c0)


def coo_jacobian(rows, cols, vals, shape) -> sp.csr_matrix:
    """Sparse Jacobian from (broadcastable) index/value arrays; duplicates are summed."""
    rows, cols, vals = np.broadcast_arrays(np.asarray(rows), np.asarray(cols), np.asarray(vals, dtype=np.float64))
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=shape)


def check_jacobian(fn, X, h: float = 1e-6, seed: int = 0, n_dirs: int = 6, full_max: int = 300) -> float:
    """Max relative error of ``J(X)`` (from ``fn(X) -> (phi, J)``) against central differences.

    For ``N <= full_max`` every column is differenced (error relative to ``max|J|``); otherwise
    ``n_dirs`` random directions ``d`` compare ``J d`` with ``(phi(X+hd) - phi(X-hd)) / 2h``. For an
    at most quadratic family the central difference is exact up to rounding, so a correct Jacobian
    gives ~1e-8 or less, a wrong entry O(1).
    """
    X = np.asarray(X, dtype=np.float64).ravel()
    phi0, J = fn(X)
    J = sp.csr_matrix(J)
    N = X.size
    if N <= full_max:
        Jfd = np.empty((np.size(phi0), N))
        for j in range(N):
            e = np.zeros(N)
            e[j] = h
            Jfd[:, j] = (np.asarray(fn(X + e)[0]) - np.asarray(fn(X - e)[0])) / (2 * h)
        Jd = J.toarray()
        scale = max(np.abs(Jd).max(initial=0.0), np.abs(Jfd).max(initial=0.0), 1e-300)
        return float(np.abs(Jd - Jfd).max(initial=0.0) / scale)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n_dirs):
        d = rng.standard_normal(N)
        d /= np.linalg.norm(d)
        fd = (np.asarray(fn(X + h * d)[0]) - np.asarray(fn(X - h * d)[0])) / (2 * h)
        jd = J @ d
        den = max(np.linalg.norm(fd), np.linalg.norm(jd), 1e-300)
        worst = max(worst, float(np.linalg.norm(fd - jd) / den))
    return worst
