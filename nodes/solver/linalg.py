"""Sparse symmetric positive definite solves for the guided projection step.

A :class:`Backend` factorizes the SPD matrix ``A = HᵀWH + KᵀK + ε²I`` of one guided projection step
and solves with it. The symbolic analysis (fill-reducing ordering, elimination tree) is kept and
reused as long as the sparsity pattern of ``A`` does not change, so that every later iteration only
pays the numeric refactorization.

Backends (measured figures: docs/solver.md and docs/benchmarks.md):

* ``"cholmod"``: CHOLMOD supernodal Cholesky through scikit-sparse 0.4.16 (``sksparse.cholmod``).
  ``analyze`` once per pattern, then ``Factor.cholesky_inplace`` per iteration. The fast path.
* ``"splu"``: scipy's SuperLU in symmetric mode (``permc_spec="MMD_AT_PLUS_A"``,
  ``diag_pivot_thresh=0``, ``SymmetricMode=True``): pip-only fallback, 1.5-5x slower. SuperLU has
  no separate symbolic phase in scipy, so every factorization is complete.
* ``"banded"``: LAPACK's banded Cholesky (``scipy.linalg.cholesky_banded``, ``?pbtrf``) after a reverse
  Cuthill-McKee ordering computed once per pattern. More flops than a sparse factorization, but dense
  blocked kernels: on the 2D Airy systems (2-ring fits, bandwidth ~ 4 sqrt(n)) 2-5x faster than CHOLMOD
  up to 12k unknowns (measured table in ``BandedBackend``); hopeless for wide bands (3D shells).
* ``"auto"``: ``cholmod`` if importable, else ``splu``. Callers that know their systems have a narrow
  band ask for ``"banded"`` (the 2D guided projection does: ``solve_plane_gp``; so does the shell step's Schur
  complement on nodal s, phi: 53 ms against SuperLU's 188 ms at 2265 unknowns, bandwidth 382, one thread).
The choice is deterministic (never by timing), so a run gives the same numbers every time.

Plain ``scipy.sparse.linalg.spsolve`` is never used: it took hundreds of seconds on such systems.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from nodegraph.fingerprint import register_environment

__all__ = ["Backend", "BandedBackend", "CholmodBackend", "SpluBackend", "cholmod_available",
           "make_backend"]


def cholmod_available() -> bool:
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


def backend_fingerprint() -> str:
    """The sparse factorization ``"auto"`` picks on this machine and the library versions: CHOLMOD and
    SuperLU results differ in the last digits, so this enters the cache keys of the nodes using them."""
    from importlib.metadata import PackageNotFoundError, version

    def v(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "absent"

    return f"{'cholmod' if cholmod_available() else 'splu'}; scikit-sparse {v('scikit-sparse')}; scipy {v('scipy')}"


# it enters the keys of the nodes whose code uses this module or nodes.fem (which picks CHOLMOD alike)
register_environment("sparse_backend", backend_fingerprint, used_by=(__name__, "nodes.fem"))


def _as_csc(A) -> sp.csc_matrix:
    A = sp.csc_matrix(A, dtype=np.float64)
    A.sum_duplicates()
    A.sort_indices()
    return A


class Backend:
    """Factorize an SPD sparse matrix, then solve with it. ``name`` says which library is used.

    ``n_analyze`` counts symbolic analyses, ``n_factor`` numeric factorizations.
    """

    name = "abstract"

    def __init__(self) -> None:
        self.n_analyze = 0
        self.n_factor = 0

    def factorize(self, A) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def solve(self, b: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


def _system_openblas():
    """ctypes handle of the system OpenBLAS that CHOLMOD links (not numpy's bundled copy), or None."""
    import ctypes

    try:
        with open("/proc/self/maps") as fh:
            paths = {ln.split()[-1] for ln in fh if "openblas" in ln.lower() and "numpy.libs" not in ln}
    except OSError:
        return None
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
            lib.openblas_get_num_threads.restype = ctypes.c_int
            lib.openblas_set_num_threads.argtypes = [ctypes.c_int]
            return lib
        except (OSError, AttributeError):
            continue
    return None


class CholmodBackend(Backend):
    """CHOLMOD (scikit-sparse): ``analyze`` once per sparsity pattern, then ``cholesky_inplace``.

    Matrices with fewer than ``single_thread_below`` rows are factorized with the system OpenBLAS
    limited to one thread: their supernodes are small, and on a shared 2-core machine threaded BLAS
    made such refactorizations 2-3x slower (measured: 16 ms vs 42 ms at 1.5k unknowns, load 6).

    ``mode="auto"`` uses CHOLMOD's simplicial (column-by-column, no BLAS) factorization below
    ``simplicial_below`` rows and the supernodal one above. CHOLMOD's own switch (flops / nnz(L) >= 40)
    picks supernodal for the 2D Airy systems, whose supernodes are too small for BLAS to pay off with one
    thread. Measured on the 2D systems of bench/fig14.py (2-ring cubic fits, 61 entries per row; best of 7,
    one BLAS thread, 15 Dec): 737 rows 5.6 ms supernodal / 3.3 ms simplicial, 1502 rows 17.7 / 12.5,
    3080 rows 42 / 54, 6152 rows 105 / 187. Both give the same factor up to rounding."""

    name = "cholmod"

    def __init__(self, ordering_method: str = "default", single_thread_below: int = 20000,
                 mode: str = "auto", simplicial_below: int = 2000) -> None:
        super().__init__()
        from sksparse import cholmod

        if mode not in ("auto", "simplicial", "supernodal"):
            raise ValueError(f"CHOLMOD mode must be 'auto', 'simplicial' or 'supernodal', got {mode!r}")
        self._cholmod = cholmod
        self._blas = _system_openblas()
        self._single_below = int(single_thread_below)
        self._ordering = ordering_method
        self._mode = mode
        self._simplicial_below = int(simplicial_below)
        self.mode_used = ""
        self._factor = None
        self._indptr = None
        self._indices = None

    def factorize(self, A) -> None:
        A = _as_csc(A)
        if self._factor is None or not _same_pattern(self._indptr, self._indices, A):
            mode = self._mode
            if mode == "auto":
                mode = "simplicial" if A.shape[0] < self._simplicial_below else "supernodal"
            self._factor = self._cholmod.analyze(A, mode=mode, ordering_method=self._ordering)
            self.mode_used = mode
            self._indptr = A.indptr.copy()
            self._indices = A.indices.copy()
            self.n_analyze += 1
        with self._blas_threads(A.shape[0]):
            try:
                self._factor.cholesky_inplace(A)
            except self._cholmod.CholmodNotPositiveDefiniteError as e:
                raise np.linalg.LinAlgError(f"CHOLMOD: matrix not positive definite ({e})") from None
        self.n_factor += 1

    @contextmanager
    def _blas_threads(self, n_rows: int):
        """One BLAS thread for small systems (factorization and the triangular solves alike: a threaded
        solve of a 1.5k system took 9 ms instead of 0.2 ms on the loaded machine)."""
        limit = self._blas is not None and n_rows < self._single_below
        if limit:
            old = self._blas.openblas_get_num_threads()
            self._blas.openblas_set_num_threads(1)
        try:
            yield
        finally:
            if limit:
                self._blas.openblas_set_num_threads(old)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._factor is None:
            raise RuntimeError("factorize() must be called before solve()")
        b = np.asarray(b, dtype=np.float64)
        with self._blas_threads(b.shape[0]):
            return np.asarray(self._factor(b))


class SpluBackend(Backend):
    """scipy SuperLU in symmetric mode (no spsolve): the pip-only fallback."""

    name = "splu"

    def __init__(self) -> None:
        super().__init__()
        self._lu = None

    def factorize(self, A) -> None:
        A = _as_csc(A)
        self._lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                             options=dict(SymmetricMode=True))
        self.n_analyze += 1
        self.n_factor += 1

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._lu is None:
            raise RuntimeError("factorize() must be called before solve()")
        return self._lu.solve(np.asarray(b, dtype=np.float64))


def _same_pattern(indptr, indices, A) -> bool:
    return (indptr is not None and indptr.shape == A.indptr.shape and indices.shape == A.indices.shape
            and np.array_equal(indptr, A.indptr) and np.array_equal(indices, A.indices))


class BandedBackend(Backend):
    """LAPACK banded Cholesky (``scipy.linalg.cholesky_banded``) in a reverse Cuthill-McKee ordering.

    The ordering, the bandwidth and the scatter of A's entries into LAPACK's lower band storage are
    computed once per sparsity pattern; a refactorization is one scatter and one ``?pbtrf`` (dense
    blocked kernels, so it runs near BLAS speed although it does more flops than a sparse Cholesky).
    Small systems use one BLAS thread (as :class:`CholmodBackend`). Measured on the 2D Airy systems of
    bench/fig14.py (one thread, best of 5, 15 Dec): 737 unknowns, bandwidth 147: 0.8 ms (CHOLMOD simplicial
    3.5); 1502 / 200: 3.4 ms (13.9); 3080 / 295: 10 ms (48 supernodal); 6152 / 415: 35 ms (117);
    12447 / 586: 135 ms (275). On a 3D shell system of the demo (1807 unknowns, bandwidth 459) 10 ms
    against CHOLMOD's 6.5 ms, and hopeless on the 21774-unknown shell systems (bandwidth 3878).

    A pattern whose band needs more than ``max_band_bytes`` of storage ((bandwidth + 1) x n doubles) or more
    than ``max_band_flops`` (n (bandwidth + 1)², ~1 s at the measured 20-40 GFLOP/s) is factorized by
    ``fallback`` instead (``name`` then says so); without a fallback that is a MemoryError."""

    def __init__(self, max_band_bytes: float = 256e6, max_band_flops: float = 2e10,
                 single_thread_below: int = 20000, fallback: Backend | None = None) -> None:
        super().__init__()
        self.max_band_bytes = float(max_band_bytes)
        self.max_band_flops = float(max_band_flops)
        self._single_below = int(single_thread_below)
        self.fallback = fallback
        self._use_fallback = False
        self._indptr = self._indices = None
        self._c = None
        self.bandwidth = -1

    @property
    def name(self) -> str:
        return f"banded (band too wide: {self.fallback.name})" if self._use_fallback else "banded"

    def analyze(self, A) -> None:
        """Ordering and scatter map of A's pattern (A: CSC, canonical, symmetric with both triangles
        stored, as the solver assembles it; the entries on and below the diagonal of the reordered
        matrix are used)."""
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        n = A.shape[0]
        perm = reverse_cuthill_mckee(A.tocsr(), symmetric_mode=True)
        inv = np.empty(n, dtype=np.int64)
        inv[perm] = np.arange(n)
        col = np.repeat(np.arange(n), np.diff(A.indptr))
        r, c = inv[A.indices], inv[col]  # permuted coordinates of every stored entry
        low = r >= c
        bw = int((r - c)[low].max(initial=0))
        self.bandwidth = bw
        self._indptr, self._indices = A.indptr.copy(), A.indices.copy()
        self.n_analyze += 1
        self._use_fallback = False
        if (bw + 1) * n * 8 > self.max_band_bytes or n * (bw + 1) ** 2 > self.max_band_flops:
            if self.fallback is None:
                self._indptr = self._indices = None  # not analysed: the next call tries again
                raise MemoryError(f"banded backend: bandwidth {bw} at {n} unknowns needs "
                                  f"{(bw + 1) * n * 8 / 1e6:.0f} MB of band storage and {n * (bw + 1) ** 2:.1e} "
                                  f"flops (limits {self.max_band_bytes / 1e6:.0f} MB, {self.max_band_flops:.0e})")
            self._use_fallback = True
            return
        self._perm, self._src = perm, np.flatnonzero(low)
        self._dst = (r - c)[low] * n + c[low]  # row (r - c), column c of the (bw + 1, n) lower band
        self._shape = (bw + 1, n)

    def factorize(self, A) -> None:
        import scipy.linalg as sl

        A = _as_csc(A)
        if not _same_pattern(self._indptr, self._indices, A):
            self.analyze(A)
        if self._use_fallback:
            self.fallback.factorize(A)
            self.n_factor += 1
            return
        ab = np.zeros(self._shape)
        ab.ravel()[self._dst] = A.data[self._src]
        with _blas_limit(A.shape[0] < self._single_below):
            try:
                self._c = sl.cholesky_banded(ab, lower=True, overwrite_ab=True, check_finite=False)
            except np.linalg.LinAlgError as e:
                raise np.linalg.LinAlgError(f"banded Cholesky: matrix not positive definite ({e})") from None
        self.n_factor += 1

    def solve(self, b: np.ndarray) -> np.ndarray:
        import scipy.linalg as sl

        if self._use_fallback:
            return self.fallback.solve(b)
        if self._c is None:
            raise RuntimeError("factorize() must be called before solve()")
        b = np.asarray(b, dtype=np.float64)
        x = np.empty_like(b)
        with _blas_limit(b.shape[0] < self._single_below):
            x[self._perm] = sl.cho_solve_banded((self._c, True), b[self._perm], check_finite=False)
        return x


_CONTROLLER = None


@contextmanager
def _blas_limit(single: bool):
    """One thread for the BLAS behind scipy's LAPACK (threadpoolctl) while ``single``. The controller (which
    finds the loaded BLAS libraries: 0.55 ms per ``threadpool_limits`` call) is made once, after scipy.linalg
    is loaded; a limit through it costs 0.01 ms."""
    global _CONTROLLER
    if not single:
        yield
        return
    if _CONTROLLER is None:
        import scipy.linalg  # noqa: F401  (its BLAS must be loaded before the controller looks)
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    with _CONTROLLER.limit(limits=1, user_api="blas"):
        yield


BACKENDS = ("auto", "cholmod", "splu", "banded")


def _sparse_default() -> Backend:
    return CholmodBackend() if cholmod_available() else SpluBackend()


def make_backend(name: str = "auto") -> Backend:
    """``"auto"`` (cholmod if scikit-sparse imports, else splu), ``"cholmod"``, ``"splu"`` or ``"banded"``
    (:class:`BandedBackend`, with the auto backend for patterns whose band is too wide); a Backend is
    returned as is."""
    if isinstance(name, Backend):
        return name
    if name == "auto":
        return _sparse_default()
    if name == "cholmod":
        if not cholmod_available():
            raise ImportError("backend 'cholmod' needs scikit-sparse==0.4.16 (with libsuitesparse-dev); "
                              "use backend='splu', 'banded' or 'auto'")
        return CholmodBackend()
    if name == "splu":
        return SpluBackend()
    if name == "banded":
        return BandedBackend(fallback=_sparse_default())
    raise ValueError(f"unknown linear solver backend {name!r}; use one of {', '.join(BACKENDS)}")
