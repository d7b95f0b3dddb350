"""EQLM: online least-squares updates of a Q-network's output layer (thesis §2.3.3, §6.2).

The output layer beta (N x m, the last hidden layer's N3 outputs plus a constant 1, so the
bias is a row of beta) is updated by block recursive least squares (Eq. 2.43-2.46) while
every other weight stays frozen. The literal form builds the N x N matrix K_t (O(N^3))
and drifts in float32; here P = A^+ is kept in float64 (or, on request, float32 with
everything but P in float64: ``EQLMConfig.precision``) and updated in the gain form

    S = H P H^T + I_k                    (k x k, Cholesky-factorised)
    G = P H^T S^-1                       (N x k)
    beta' = beta + G (T - H beta)
    P'    = P - G S G^T = P - W^T W      (symmetric downdate, W = L^-1 H P, S = L L^T)

which is algebraically the literal update (K P H^T = G, K P = P - G H P) at O(N^2 k).

Eq. 6.5's A0^+ = beta_0 (H^T T)^+ has rank m (the outputs, 27 against N = 301): P = U V^T
with U = beta_0 and V^T = (H^T T)^+, both N x m. The update keeps that form with V fixed,
since P' = (I - G H) P = (U - G H U) V^T, and with Z = S^-T H V (S = (H U)(H V)^T + I)
the gain is G = U Z^T, so

    U'    = U (I_m - Z^T H U)
    beta' = beta + U Z^T (T - H beta)

at O(N m k) instead of O(N^2 k), with no N x N matrix at all (:class:`LowRankP`,
:func:`eqlm_update_low_rank`): the same P in exact arithmetic, about a seventh of the
arithmetic of the general form at the thesis's sizes.
Every function takes an optional leading agent dimension and treats agents independently:
an agent whose S is not positive definite, or whose inputs are not finite, is reported
and left unchanged, never allowed to corrupt the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from agents.kernels import matmul

Array = NDArray[np.float64]
_DTYPES = (torch.float64, torch.float32)


class EQLMError(ValueError):
    """Inputs of the wrong shape, or a degenerate initialisation; names the agent."""


@dataclass
class UpdateReport:
    """Which agents of a batch were updated; ``failed`` maps agent index to the reason."""

    failed: dict[int, str]


def _batched(*arrays: Any) -> tuple[list[Any], bool]:
    single = arrays[0].ndim == 2
    return [a[None] if single else a for a in arrays], single


def _check(P: Any, beta: Any, H: Any, T: Any) -> None:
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


def _all_finite(x: torch.Tensor) -> torch.Tensor:
    """Per agent (leading dimension), whether every element of ``x`` is finite: numpy's
    kernel on the CPU (torch's float64 ``isfinite`` is about 10x slower there)."""
    if x.device.type == "cpu":
        return torch.from_numpy(np.isfinite(x.numpy()).reshape(x.shape[0], -1).all(axis=1))
    return torch.isfinite(x).flatten(1).all(1)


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


def _as_tensors(
    P: Any, beta: Any, H: Any, T: Any, inplace: bool
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, bool]:
    """The four inputs as torch tensors (numpy arrays: zero-copy views) with a leading agent
    dimension; P keeps float32 if it is float32, everything else takes beta's dtype."""
    if isinstance(P, torch.Tensor):
        if not isinstance(beta, torch.Tensor) or beta.dtype not in _DTYPES:
            raise EQLMError("with P a tensor, beta must be a float32 or float64 tensor")
        if P.dtype not in _DTYPES:
            raise EQLMError(f"P must be float32 or float64, not {P.dtype}")
        if inplace and not (P.is_contiguous() and beta.is_contiguous()):
            raise EQLMError("inplace=True needs P and beta as contiguous tensors")
        work = {"dtype": beta.dtype, "device": beta.device}
        Ht, Tt = torch.as_tensor(H, **work), torch.as_tensor(T, **work)  # type: ignore[arg-type]
        (Pt, Bt, Ht, Tt), single = _batched(P, beta, Ht, Tt)
        return Pt, Bt, Ht, Tt, single
    p_dtype = np.float32 if np.asarray(P).dtype == np.float32 else np.float64
    if inplace and not all(
        isinstance(x, np.ndarray) and x.dtype == dtype and x.flags.c_contiguous
        for x, dtype in ((P, p_dtype), (beta, np.float64))
    ):
        raise EQLMError(
            "inplace=True needs P (float64 or float32) and beta (float64) as C-contiguous arrays"
        )
    arrays = [np.asarray(P, dtype=p_dtype)] + [np.asarray(x, np.float64) for x in (beta, H, T)]
    (Pn, Bn, Hn, Tn), single = _batched(*arrays)
    Pt, Bt, Ht, Tt = (torch.from_numpy(np.ascontiguousarray(x)) for x in (Pn, Bn, Hn, Tn))
    return Pt, Bt, Ht, Tt, single


def eqlm_update(
    P: Any,
    beta: Any,
    H: Any,
    T: Any,
    symmetric: bool = True,
    report: UpdateReport | None = None,
    inplace: bool = False,
    resymmetrise: bool | None = None,
) -> tuple[Any, Any]:
    """One EQLM update in the gain form (see the module docstring).

    P is float64, or float32 to halve the memory traffic that bounds many agents: then P
    alone is float32 (stored, ``H P`` and the downdate), while S, its Cholesky factor, the
    gain, the residual and beta stay in beta's dtype (float64, except on a device without
    it). numpy arrays work on the CPU; torch tensors on any device.

    Args:
        P: (.., N, N) current A^+; symmetric positive definite unless ``symmetric=False``.
        beta: (.., N, m) output weights (bias row included).
        H: (.., k, N) hidden features of the batch (with the constant 1 column).
        T: (.., k, m) targets.
        symmetric: use the symmetric downdate P - G S G^T; False uses P - G H P, which is
            what the thesis's (non-symmetric) Eq. 6.5 initialisation needs (float64 only).
        report: filled with the agents that could not be updated (left unchanged).
        inplace: overwrite ``P`` and ``beta`` (contiguous arrays or tensors) instead of
            allocating new ones: for hundreds of agents P is hundreds of MB, and a fresh
            buffer per update costs more than the arithmetic.
        resymmetrise: set P to (P + P^T) / 2 after the downdate. On the CPU, P - W^T W
            comes out symmetric to within a unit or two in the last place (exactly with
            MKL on an Intel Xeon, not on an AMD EPYC), and this pass would double the
            memory traffic, so the default (None) does it only on other devices, whose
            batched products promise less.

    Returns:
        (P_new, beta_new): new arrays (tensors for tensor inputs), or ``P`` and ``beta``
        themselves when ``inplace``.
    """
    Pt, Bt, Ht, Tt, single = _as_tensors(P, beta, H, T, inplace)
    _check(Pt, Bt, Ht, Tt)
    if not symmetric and Pt.dtype != Bt.dtype:
        raise EQLMError("a float32 P needs the symmetric downdate (symmetric=True)")
    k = Ht.shape[1]
    finite = _all_finite(Ht) & _all_finite(Tt)
    eye = torch.eye(k, dtype=Bt.dtype, device=Bt.device)
    # The N x N products run in P's dtype; the k x N results go on in beta's (a no-op
    # when both are float64).
    HP = (Ht.to(Pt.dtype) @ Pt).to(Bt.dtype)  # (b, k, N)
    S = HP @ Ht.transpose(1, 2) + eye
    if symmetric:
        L, info = torch.linalg.cholesky_ex(S)
        ok = (finite & (info == 0))[:, None, None]
        L = torch.where(ok, L, eye)  # failed agents: solve harmlessly, then zero below
        # G S G^T = (HP)^T S^-1 (HP) = W^T W with W = L^-1 H P: the downdate is a
        # product of a matrix with its own transpose, so P stays symmetric by
        # construction up to the BLAS's rounding, and P is read once and written once
        # (what bounds 512 agents).
        W = torch.where(ok, torch.linalg.solve_triangular(L, HP, upper=False), 0.0)
        Gt = torch.linalg.solve_triangular(L.transpose(1, 2), W, upper=True)  # S^-1 H P
        Wp = W.to(Pt.dtype)
        left, right = Wp.transpose(1, 2), Wp
    else:
        # P not symmetric (Eq. 6.5): G = P H^T S^-1, i.e. S^T G^T = H P^T, and P' = P - G H P.
        Gt, info = torch.linalg.solve_ex(S.transpose(1, 2), Ht @ Pt.transpose(1, 2))
        ok = (finite & (info == 0))[:, None, None]
        Gt = torch.where(ok, Gt, 0.0)
        HP = torch.where(ok, HP, 0.0)  # a NaN row must not reach P through 0 * NaN
        left, right = Gt.transpose(1, 2), HP
    G = Gt.transpose(1, 2)
    residual = torch.where(ok, Tt - Ht @ Bt, 0.0)
    if inplace:
        P_new = Pt.baddbmm_(left, right, alpha=-1.0)
        beta_new = Bt.baddbmm_(G, residual)
    else:
        P_new = torch.baddbmm(Pt, left, right, alpha=-1.0)
        beta_new = torch.baddbmm(Bt, G, residual)
    if P_new.device.type != "cpu" if resymmetrise is None else resymmetrise:
        # (a + b) / 2 rounds the same as (b + a) / 2: exactly symmetric whatever the kernel.
        P_new.copy_(torch.add(P_new, P_new.transpose(1, 2)).mul_(0.5))
    if report is not None:
        for i in torch.nonzero(~ok.flatten()).flatten().tolist():
            report.failed[i] = (
                "non-finite features or targets"
                if not bool(finite[i])
                else "H P H^T + I is singular or not positive definite"
            )
    if inplace:
        # The caller's own objects: an array viewing a tensor viewing the caller's array
        # would chain one more pair onto P at every update (a leak of the whole history).
        return P, beta
    if isinstance(P, torch.Tensor):
        return (P_new[0], beta_new[0]) if single else (P_new, beta_new)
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
    """Eq. 6.5: A0^+ = beta_0 (H^T T)^+ (keeps the pretrained beta_0), as an N x N matrix
    (:func:`init_thesis_low_rank` gives its two factors).

    Raises:
        EQLMError: when H^T T is degenerate (rank below m) for some agent, naming it.
    """
    (beta0, H, T), single = _batched(*(np.asarray(x, np.float64) for x in (beta0, H, T)))
    P0 = beta0 @ _pinv_HtT(H, T, rcond)
    return P0[0] if single else P0


@dataclass
class LowRankP:
    """P = U V^T for a batch of agents, U and V (A, N, m) float64, C-contiguous (the
    module docstring). Indexing by agents gives (copies of) their factors."""

    U: Array
    V: Array

    def full(self) -> Array:
        """P itself, (A, N, N)."""
        return self.U @ np.swapaxes(self.V, 1, 2)

    def __getitem__(self, index: Any) -> LowRankP:
        return LowRankP(np.ascontiguousarray(self.U[index]), np.ascontiguousarray(self.V[index]))

    def __setitem__(self, index: Any, value: LowRankP) -> None:
        self.U[index], self.V[index] = value.U, value.V

    def __len__(self) -> int:
        return int(self.U.shape[0])

    def repeat(self, n: int) -> LowRankP:
        """Each agent's factors ``n`` times over, agent by agent (``np.repeat``)."""
        return LowRankP(
            np.ascontiguousarray(np.repeat(self.U, n, axis=0)),
            np.ascontiguousarray(np.repeat(self.V, n, axis=0)),
        )


def repeat_agents(P: Any, n: int) -> Any:
    """Each agent's P ``n`` times over (an array or a :class:`LowRankP`)."""
    if isinstance(P, LowRankP):
        return P.repeat(n)
    return np.ascontiguousarray(np.repeat(P, n, axis=0))


def init_thesis_low_rank(beta0: Array, H: Array, T: Array, rcond: float = 1e-10) -> LowRankP:
    """Eq. 6.5's A0^+ as its factors, U = beta_0 and V^T = (H^T T)^+ (batched: a single
    agent's arrays get a leading agent dimension of 1).

    Raises:
        EQLMError: when H^T T is degenerate (rank below m) for some agent, naming it.
    """
    (beta0, H, T), _ = _batched(*(np.asarray(x, np.float64) for x in (beta0, H, T)))
    Vt = _pinv_HtT(H, T, rcond)  # (b, m, N)
    # U is a copy: the caller's beta_0 is usually the agents' beta, which updates apart.
    return LowRankP(np.array(beta0, order="C"), np.ascontiguousarray(np.swapaxes(Vt, 1, 2)))


def _pinv_HtT(H: Array, T: Array, rcond: float) -> Array:
    """(H^T T)^+ of a batch, refusing a degenerate one (rank below m), naming the agent."""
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
    return np.asarray(np.linalg.pinv(HtT, rcond=rcond), np.float64)


def eqlm_update_low_rank(
    P: LowRankP, beta: Array, H: Array, T: Array, report: UpdateReport | None = None
) -> None:
    """One EQLM update of agents whose P = U V^T (the module docstring), in place: U and
    beta change, V never does. Agents with non-finite inputs or a singular S are reported
    and left unchanged. numpy arrays on the CPU, float64."""
    U, V, B = (torch.from_numpy(x) for x in (P.U, P.V, beta))
    Ht, Tt = (torch.from_numpy(np.asarray(x, np.float64)) for x in (H, T))
    if U.shape != V.shape or B.shape[:2] != U.shape[:2] or Ht.shape[2] != U.shape[1]:
        raise EQLMError(
            f"shapes do not match: U {tuple(U.shape)}, V {tuple(V.shape)}, beta "
            f"{tuple(B.shape)}, H {tuple(Ht.shape)}; expected U, V (.., N, m), beta (.., N, m), "
            "H (.., k, N)"
        )
    k = Ht.shape[1]
    finite = _all_finite(Ht) & _all_finite(Tt)
    eye = torch.eye(k, dtype=torch.float64)
    # The products are numpy's (agents.kernels.matmul: OpenBLAS, one per agent), about
    # twice torch's at these small sizes.
    HU, HV = matmul(Ht, U), matmul(Ht, V)  # (b, k, m)
    S = matmul(HU, HV.transpose(1, 2)) + eye
    Z, info = torch.linalg.solve_ex(S.transpose(1, 2), HV)  # S^T Z = H V
    ok = (finite & (info == 0))[:, None, None]
    Zt = torch.where(ok, Z, 0.0).transpose(1, 2)  # (b, m, k); 0 leaves an agent as it was
    residual = torch.where(ok, Tt - matmul(Ht, B), 0.0)
    step = torch.where(ok, matmul(Zt, HU), 0.0)  # (b, m, m); a NaN row must not reach U
    B += matmul(U, matmul(Zt, residual))  # beta + U Z^T (T - H beta), U before its update
    U -= matmul(U, step)
    if report is not None:
        for i in torch.nonzero(~ok.flatten()).flatten().tolist():
            report.failed[i] = (
                "non-finite features or targets"
                if not bool(finite[i])
                else "H P H^T + I is singular"
            )


__all__ = [
    "EQLMError",
    "LowRankP",
    "UpdateReport",
    "eqlm_update",
    "eqlm_update_literal",
    "eqlm_update_low_rank",
    "init_regularised",
    "init_thesis",
    "init_thesis_low_rank",
    "repeat_agents",
]
