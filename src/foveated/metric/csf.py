"""Neural contrast sensitivity function of HDR-VDP-2 (Mantiuk et al. 2011, Sec. 4.4, Eq. 13).

``S(rho, L_a) = p4 * sqrt((1 - exp(-(rho / 7)^2))^p3 / (1 + (p1 rho)^p2))``, with the
parameters ``p1..p4`` interpolated linearly in log adapting luminance between six calibrated
luminance levels (``csf_params`` rows, ``csf_lums``). The CSF excludes the optical MTF (applied
to the image) and the luminance-dependent c.v.i. part (in the photoreceptor non-linearity).
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["csf_table", "ncsf", "CSF_LOG_LA"]

#: Adapting luminances of the per-band CSF lookup table of the original (256 points, 1e-5..1e5).
CSF_LOG_LA = np.log10(np.logspace(-5, 5, 256))


def _params(log_la, par, xp):
    lut = np.log10(np.asarray(par["csf_lums"], dtype=np.float64))
    tab = np.asarray(par["csf_params"], dtype=np.float64)
    if xp is np:
        ll = np.clip(log_la, lut[0], lut[-1])
        return [np.interp(ll, lut, tab[:, k + 1]) for k in range(4)]
    ll = log_la.clamp(float(lut[0]), float(lut[-1]))
    out = []
    for k in range(4):
        lut_t = torch.as_tensor(lut, dtype=ll.dtype, device=ll.device)
        val = torch.as_tensor(tab[:, k + 1], dtype=ll.dtype, device=ll.device)
        i = torch.searchsorted(lut_t, ll.detach().contiguous(), right=True).clamp(1, len(lut) - 1)
        x0, x1, y0, y1 = lut_t[i - 1], lut_t[i], val[i - 1], val[i]
        out.append(y0 + (ll - x0) / (x1 - x0) * (y1 - y0))
    return out


def ncsf(rho, log_la, par):
    """Neural CSF at spatial frequency ``rho`` (cycles/deg) and ``log10`` adapting luminance.

    Works on NumPy arrays or tensors (broadcast together); ``S(0) = 0``.
    """
    xp = np if isinstance(rho, np.ndarray) or np.isscalar(rho) else torch
    p1, p2, p3, p4 = _params(log_la, par, xp)
    if xp is np:
        rho = np.asarray(rho, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = p4 * np.sqrt((1 - np.exp(-(rho / 7) ** 2)) ** p3 / (1 + (p1 * rho) ** p2))  # Mantiuk 2011, Eq. 13
        return np.where(rho == 0, 0.0, s)
    zero = rho == 0
    r = torch.where(zero, torch.ones_like(rho), rho)
    s = p4 * torch.sqrt((1 - torch.exp(-(r / 7) ** 2)) ** p3 / (1 + (p1 * r) ** p2))      # Mantiuk 2011, Eq. 13
    return torch.where(zero, torch.zeros_like(s), s)


def csf_table(band_freq: np.ndarray, par) -> np.ndarray:
    """``(n_bands, 256)`` CSF of each band's peak frequency at the 256 table luminances."""
    return np.stack([ncsf(np.full(CSF_LOG_LA.shape, f), CSF_LOG_LA, par) for f in band_freq])


def lookup_index(log_la: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where ``log_la`` (already clamped) falls in :data:`CSF_LOG_LA`: ``(i0, frac)``, int32 and float.

    Shared by the bands of one size (the tables differ, the positions do not).
    """
    n = CSF_LOG_LA.shape[0]
    x0, step = float(CSF_LOG_LA[0]), float(CSF_LOG_LA[1] - CSF_LOG_LA[0])
    idx = (log_la - x0) / step
    i0 = idx.detach().floor().clamp_(0, n - 2).to(torch.int32)
    return i0, idx - i0.to(idx.dtype)


def lookup(table_row: torch.Tensor, log_la: torch.Tensor | None = None, *, index=None) -> torch.Tensor:
    """Linear interpolation of one row of :func:`csf_table` at ``log_la`` (already clamped).

    ``index`` is :func:`lookup_index` of ``log_la``, when already known. The gathers use 32-bit
    indices (``index_select``), much faster on the CPU than indexing with 64-bit ones.
    """
    i0, frac = lookup_index(log_la) if index is None else index
    flat = i0.view(-1)
    lo = table_row.index_select(0, flat).view(i0.shape)
    step = (table_row[1:] - table_row[:-1]).index_select(0, flat).view(i0.shape)   # table[i0 + 1] - table[i0]
    return lo + frac * step
