"""EQLM: online least-squares updates of a Q-network's output layer (thesis §2.3.3, §6.2).

The output layer beta (N x m, the last hidden layer's N3 outputs plus a constant 1, so the
bias is a row of beta) is updated by block recursive least squares (Eq. 2.43-2.46) while
every other weight stays frozen. The literal form builds the N x N matrix K_t (O(N^3))
and drifts in float32; here P = A^+ is kept in float64 and updated in the gain form

    S = H P H^T + I_k                    (k x k, Cholesky-factorised)
    G = P H^T S^-1                       (N x k)
    beta' = beta + G (T - H beta)
    P'    = P - G S G^T = P - W^T W      (symmetric downdate, W = L^-1 H P, S = L L^T)

which is algebraically the literal update (K P H^T = G, K P = P - G H P) at O(N^2 k).
Every function takes an optional leading agent dimension and treats agents independently:
an agent whose S is not positive definite, or whose inputs are not finite, is reported
and left unchanged, never allowed to corrupt the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

Array = NDArray[np.float64]


class EQLMError(ValueError):
    """Inputs of the wrong shape, or a degenerate initialisation; names the agent."""


@dataclass
class UpdateReport:
    """Which agents of a batch were updated; ``failed`` maps agent index to the reason."""

    failed: dict[int, str]


def _batched(*arrays: Array) -> tuple[list[Array], bool]:
    single = arrays[0].ndim == 2
    return [a[None] if single else a for a in arrays], single


def _check(P: Array, beta: Array, H: Array, T: Array) -> None:
    b, n, n2 = P.shape
    if (
        n != n2
        or beta.shape[:2] != (b, n)
        or H.shape[0] != b
        or H.shape[2] != n
        or T.shape[:2] != (b, H.shape[1])
        or T.shape[2] != beta.shape[2]
    ):
        raise EQLMError(
            f"shapes do not match: P {P.shape}, beta {beta.shape}, H {H.shape}, T {T.shape}; "
            "expected P (.., N, N), beta (.., N, m), H (.., k, N), T (.., k, m)"
        )


def eqlm_update_literal(P: Array, beta: Array, H: Array, T: Array) -> tuple[Array, Array]:
    """The thesis's form, Eq. 2.43-2.46, kept as the reference for the tests (O(N^3))."""
    (P, beta, H, T), single = _batched(P, beta, H, T)
    _check(P, beta, H, T)
    n, k = P.shape[1], H.shape[1]
    Ht = np.swapaxes(H, 1, 2)
    inner = np.linalg.pinv(H @ P @ Ht + np.eye(k))
    K = np.eye(n) - P @ Ht @ inner @ H
    beta_new = K @ beta + K @ P @ Ht @ T
    P_new = K @ P
    return (P_new[0], beta_new[0]) if single else (P_new, beta_new)


def eqlm_update(
    P: Array,
    beta: Array,
    H: Array,
    T: Array,
    symmetric: bool = True,
    report: UpdateReport | None = None,
    inplace: bool = False,
) -> tuple[Array, Array]:
    """One EQLM update in the gain form (see the module docstring), float64.

    Args:
        P: (.., N, N) current A^+; symmetric positive definite unless ``symmetric=False``.
        beta: (.., N, m) output weights (bias row included).
        H: (.., k, N) hidden features of the batch (with the constant 1 column).
        T: (.., k, m) targets.
        symmetric: use the symmetric downdate P - G S G^T; False uses P - G H P, which is
            what the thesis's (non-symmetric) Eq. 6.5 initialisation needs.
        report: filled with the agents that could not be updated (left unchanged).
        inplace: overwrite ``P`` and ``beta`` (contiguous float64 arrays) instead of
            allocating new ones: for hundreds of agents P is hundreds of MB, and a fresh
            buffer per update costs more than the arithmetic.

    Returns:
        (P_new, beta_new): new arrays, or ``P`` and ``beta`` themselves when ``inplace``.
    """
    if inplace and not all(
        isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous
        for x in (P, beta)
    ):
        raise EQLMError("inplace=True needs P and beta as C-contiguous float64 arrays")
    (P, beta, H, T), single = _batched(*(np.asarray(x, dtype=np.float64) for x in (P, beta, H, T)))
    _check(P, beta, H, T)
    k = H.shape[1]
    Pt, Ht, Tt, Bt = (torch.from_numpy(np.ascontiguousarray(x)) for x in (P, H, T, beta))
    finite = torch.isfinite(Ht).flatten(1).all(1) & torch.isfinite(Tt).flatten(1).all(1)
    eye = torch.eye(k, dtype=torch.float64)
    HP = Ht @ Pt  # (b, k, N)
    S = HP @ Ht.transpose(1, 2) + eye
    if symmetric:
        L, info = torch.linalg.cholesky_ex(S)
        ok = (finite & (info == 0))[:, None, None]
        L = torch.where(ok, L, eye)  # failed agents: solve harmlessly, then zero below
        # G S G^T = (HP)^T S^-1 (HP) = W^T W with W = L^-1 H P: the downdate is a
        # product of a matrix with its own transpose, so P stays symmetric by
        # construction, and P is read once and written once (what bounds 512 agents).
        W = torch.where(ok, torch.linalg.solve_triangular(L, HP, upper=False), 0.0)
        Gt = torch.linalg.solve_triangular(L.transpose(1, 2), W, upper=True)  # S^-1 H P
    else:
        # P not symmetric (Eq. 6.5): G = P H^T S^-1, i.e. S^T G^T = H P^T, and P' = P - G H P.
        Gt, info = torch.linalg.solve_ex(S.transpose(1, 2), Ht @ Pt.transpose(1, 2))
        ok = (finite & (info == 0))[:, None, None]
        Gt = torch.where(ok, Gt, 0.0)
        HP = torch.where(ok, HP, 0.0)  # a NaN row must not reach P through 0 * NaN
    G = Gt.transpose(1, 2)
    residual = torch.where(ok, Tt - Ht @ Bt, 0.0)
    if inplace:
        P_new = (
            Pt.baddbmm_(W.transpose(1, 2), W, alpha=-1.0)
            if symmetric
            else Pt.baddbmm_(G, HP, alpha=-1.0)
        )
        beta_new = Bt.baddbmm_(G, residual)
    else:
        P_new = (
            torch.baddbmm(Pt, W.transpose(1, 2), W, alpha=-1.0)
            if symmetric
            else (torch.baddbmm(Pt, G, HP, alpha=-1.0))
        )
        beta_new = torch.baddbmm(Bt, G, residual)
    if report is not None:
        for i in torch.nonzero(~ok.flatten()).flatten().tolist():
            report.failed[i] = (
                "non-finite features or targets"
                if not bool(finite[i])
                else "H P H^T + I is singular or not positive definite"
            )
    out_P, out_b = P_new.numpy(), beta_new.numpy()
    return (out_P[0], out_b[0]) if single else (out_P, out_b)


def init_regularised(H: Array, T: Array, gamma_bar: float = 1e-3) -> tuple[Array, Array]:
    """Eq. 2.32: A0 = I / gamma_bar + H^T H, P0 = A0^-1, beta0 = P0 H^T T (ridge)."""
    (H, T), single = _batched(np.asarray(H, np.float64), np.asarray(T, np.float64))
    n = H.shape[2]
    Ht = np.swapaxes(H, 1, 2)
    A0 = np.eye(n) / gamma_bar + Ht @ H
    P0: Array = np.asarray(np.linalg.inv(A0), dtype=np.float64)
    P0 = 0.5 * (P0 + np.swapaxes(P0, 1, 2))
    beta0: Array = P0 @ Ht @ T
    return (P0[0], beta0[0]) if single else (P0, beta0)


def init_thesis(beta0: Array, H: Array, T: Array, rcond: float = 1e-10) -> Array:
    """Eq. 6.5: A0^+ = beta_0 (H^T T)^+ (keeps the pretrained beta_0).

    Raises:
        EQLMError: when H^T T is degenerate (rank below m) for some agent, naming it.
    """
    (beta0, H, T), single = _batched(*(np.asarray(x, np.float64) for x in (beta0, H, T)))
    HtT = np.swapaxes(H, 1, 2) @ T  # (b, N, m)
    m = HtT.shape[2]
    sv = np.linalg.svd(HtT, compute_uv=False)  # (b, m)
    ranks = (sv > rcond * sv[:, :1]).sum(axis=1)  # the rank that pinv(rcond) will use
    bad = np.flatnonzero(np.atleast_1d(ranks) < m)
    if bad.size:
        raise EQLMError(
            f"agents {bad.tolist()}: H^T T has rank {np.atleast_1d(ranks)[bad].tolist()} "
            f"< m = {m}; the thesis initialisation needs a non-degenerate batch"
        )
    P0 = beta0 @ np.linalg.pinv(HtT, rcond=rcond)
    return P0[0] if single else P0


__all__ = [
    "EQLMError",
    "UpdateReport",
    "eqlm_update",
    "eqlm_update_literal",
    "init_regularised",
    "init_thesis",
]
