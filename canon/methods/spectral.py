"""Row 9 of the paper's tables: Global Point Signatures (Rustamov 2007).

The generalised eigenproblem ``L phi = lambda M phi`` (PSD cotangent
Laplacian ``L``, lumped mass ``M``, see :mod:`canonforms.canon.operators`) is
solved for its smallest eigenpairs; the constant eigenvectors (one per
connected component) are skipped and the next three give
``GPS(p) = (phi_1(p)/sqrt(lambda_1), phi_2(p)/sqrt(lambda_2), phi_3(p)/sqrt(lambda_3))``.

Ambiguities and how they are fixed (deterministically):

* **sign**: each eigenvector is flipped so that its mass-weighted third
  moment ``sum_i m_i phi_i^3`` is positive (ties, |moment| below 1e-12 of the
  scale, fall back to making the entry of largest magnitude positive);
* **near-equal eigenvalues** (symmetric shapes) make the basis of that
  eigenspace arbitrary; nothing can fix that without extra information, and
  the frameworks' pose normalisation absorbs the resulting rotation within the
  eigenspace only when the eigenvalues coincide exactly.  This is inherent to
  GPS and is documented, not hidden.
* **disconnected meshes**: the null space has one indicator vector per
  component; all of them are skipped, so the next eigenvectors usually live on
  a single component and the others collapse to a point (GPS describes the
  intrinsic geometry of one connected surface).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import connected_components

from ..mesh import Mesh
from ..operators import cotan_laplacian, mass_matrix
from ..registry import register

__all__ = ["laplace_beltrami_eigenpairs", "gps_embedding"]


def laplace_beltrami_eigenpairs(V, F, k: int, *, skip_constant: bool = True):
    """Smallest ``k`` non-trivial eigenpairs of ``L phi = lambda M phi``.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    k : int
        Number of eigenpairs wanted after the constant ones are skipped.

    Returns
    -------
    evals : (k,) float64, ascending
    evecs : (n, k) float64, M-orthonormal (``evecs.T @ M @ evecs = I``)
    """
    n = len(V)
    L = cotan_laplacian(V, F)
    M = mass_matrix(V, F).tocsc()
    adj = (L != 0).astype(np.int8)
    n_comp = connected_components(adj, directed=False)[0] if skip_constant else 0
    want = k + n_comp
    if want >= n - 1:
        raise ValueError(f"mesh with {n} vertices is too small for {k} eigenpairs")
    mdiag = M.diagonal()
    if np.any(mdiag <= 0):
        # an isolated vertex has zero mass: the pencil is singular there
        raise ValueError(
            f"{int(np.sum(mdiag <= 0))} vertex(es) have zero area (unreferenced or only in"
            " degenerate faces); remove them first (canonforms.canon.meshops.remove_unreferenced)"
        )
    # shift-invert just below 0: L - sigma M is then positive definite
    # (relative to the spectrum's top, about L_ii / m_i; lambda_1 is ~1/n of that)
    sigma = -1e-8 * float(L.diagonal().mean() / mdiag.mean())
    # a fixed start vector: ARPACK's own is random, which makes the basis of a near-degenerate
    # eigenspace (a symmetric shape) differ from run to run
    v0 = np.random.default_rng(0).uniform(-1.0, 1.0, n)
    try:
        evals, evecs = sla.eigsh(L.tocsc(), k=want, M=M, sigma=sigma, which="LM", v0=v0)
    except (sla.ArpackNoConvergence, RuntimeError):
        A = L.toarray()
        import scipy.linalg as la

        evals, evecs = la.eigh(A, M.toarray(), subset_by_index=[0, want - 1])
    order = np.argsort(evals)
    evals, evecs = evals[order][n_comp:], evecs[:, order][:, n_comp:]
    return evals, evecs


def gps_embedding(V, F, n_components: int = 3) -> np.ndarray:
    """GPS coordinates ``(n, n_components)``; see the module docstring for conventions."""
    evals, evecs = laplace_beltrami_eigenpairs(V, F, n_components)
    if np.any(evals <= 0):
        raise ValueError("non-positive non-trivial eigenvalue: the mesh has a degenerate Laplacian")
    m = mass_matrix(V, F).diagonal()
    X = evecs / np.sqrt(evals)
    for c in range(X.shape[1]):
        mom = float(np.sum(m * X[:, c] ** 3))
        scale = float(np.sum(m * np.abs(X[:, c]) ** 3))
        if abs(mom) > 1e-12 * scale:
            s = np.sign(mom)
        else:
            s = np.sign(X[np.argmax(np.abs(X[:, c])), c])
        X[:, c] *= s if s != 0 else 1.0
    return X


@register("gps", label="GPS")
def gps(mesh: Mesh, *, device=None):
    """Global Point Signature canonical form (Rustamov 2007): first three GPS coordinates.

    Host-side sparse eigen-solve (scipy ARPACK shift-invert); ``device`` is
    accepted for a uniform API and ignored.  Needs no geodesics.
    """
    return gps_embedding(mesh.vertices, mesh.faces, 3)
