"""A linear solve with some rows held: the global step with hard constraints."""
from __future__ import annotations

import numpy as np

__all__ = ["hard_solve"]


def hard_solve(x0, H, C, free, fac, fixed_rhs):
    """The solve ``rhs -> x`` of ``A x = rhs`` with rows ``H`` held at ``C``:
    ``x[H] = C``, ``x_f = A_ff⁻¹ (rhs_f − A_fH C)``.

    Parameters
    ----------
    x0 : (n, d) ndarray, the shape and dtype of ``x``
    H : (l,) int array, held rows; C : (l, d) their values
    free : (n − l,) int array, the other rows
    fac : callable, ``b -> A_ff⁻¹ b`` (a factorisation of the free block)
    fixed_rhs : (n − l, d) ndarray, ``A_fH C``

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> A = sp.diags([[-1.0] * 3, [2.0] * 4, [-1.0] * 3], [-1, 0, 1]).tocsr()
    >>> H, free = np.array([0, 3]), np.array([1, 2])
    >>> C = np.array([[0.0], [3.0]])
    >>> Aff = A[free][:, free].toarray()
    >>> solve = hard_solve(np.zeros((4, 1)), H, C, free, lambda b: np.linalg.solve(Aff, b), A[free][:, H] @ C)
    >>> solve(np.zeros((4, 1))).ravel().tolist()
    [0.0, 1.0, 2.0, 3.0]
    """
    def solve(rhs):
        x = np.empty_like(x0)
        x[H] = C
        if free.size:
            x[free] = fac(rhs[free] - fixed_rhs)
        return x
    return solve
