"""Photoreceptor non-linearity: luminance to a JND-scaled response, cones and rods separately.

HDR-VDP-2 (Mantiuk et al. 2011, Sec. 4.2, Eq. 4-7): the response is the integral of the
photoreceptor's sensitivity over log luminance, so equal response steps are equally
detectable; ``peak_sensitivity`` scales it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

__all__ = ["apply_lut", "joint_rod_cone_sens", "jnd_tables", "rod_sens"]

LOG_L_MIN, LOG_L_MAX, LUT_SIZE = -5.0, 5.0, 2048


def joint_rod_cone_sens(L: np.ndarray, csf_sa) -> np.ndarray:
    """Joint cone-and-rod sensitivity (c.v.i. inverse; Mantiuk 2011, Eq. 8, parameters p5-p8)."""
    s1, drop, trans, low = csf_sa
    return s1 * ((drop / L) ** trans + 1.0) ** -low


def rod_sens(L: np.ndarray, csf_sr_par) -> np.ndarray:
    """Rod sensitivity, a two-sided log-Gaussian-like peak at ``peak_l`` (HDR-VDP 2.2)."""
    peak_l, low_s, low_exp, high_s, high_exp, rod_s = csf_sr_par
    d = np.abs(np.log10(L / peak_l))
    s = np.where(L > peak_l, np.exp(-(d ** high_exp) / high_s), np.exp(-(d ** low_exp) / low_s))
    return s * 10.0 ** rod_s


def jnd_tables(par) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(log10 L, cone response, rod response)`` lookup tables, 2048 points from 1e-5 to 1e5 cd/m^2.

    The cone sensitivity is half of what remains of the joint sensitivity once the rods' share
    is removed, evaluated at twice the luminance (each of L and M sees about half of it).
    """
    L = np.logspace(LOG_L_MIN, LOG_L_MAX, LUT_SIZE)
    log_l = np.log10(L)
    s_A = joint_rod_cone_sens(L, par["csf_sa"])
    s_R = rod_sens(L, par["csf_sr_par"]) * 10.0 ** par["rod_sensitivity"]
    s_C = 0.5 * np.interp(np.minimum(2 * L, L[-1]), L, np.maximum(s_A - s_R, 1e-3))

    def integrate(S):
        # response(l) = integral of S(L) d(log L) (Mantiuk 2011, Eq. 6); ln 10 from d(log10 L) = dL / (L ln 10)
        dR = S * np.log(10.0)
        out = np.zeros_like(dR)
        out[1:] = np.cumsum(0.5 * (dR[1:] + dR[:-1]) * np.diff(log_l))
        return out * par["sensitivity_correction"]

    return log_l, integrate(s_C), integrate(s_R)


@lru_cache(maxsize=16)
def jnd_tables_cached(csf_sa: tuple, csf_sr_par: tuple, rod_sensitivity: float, sensitivity_correction: float):
    """:func:`jnd_tables` cached by its parameters."""
    return jnd_tables({"csf_sa": csf_sa, "csf_sr_par": csf_sr_par, "rod_sensitivity": rod_sensitivity,
                       "sensitivity_correction": sensitivity_correction})


def apply_lut(x: torch.Tensor, lut: torch.Tensor, origin: float, step: float, *,
              inplace: bool = False) -> torch.Tensor:
    """Piecewise-linear lookup of ``log10(x)`` in an equally spaced table (x clamped to its range).

    The table's slopes are gathered with its values (one gather per element instead of two
    of ``lut``). With ``inplace`` (no gradient) ``x`` itself is overwritten by the result and returned;
    otherwise ``x`` is not modified. The gathers use 32-bit indices (``index_select``), several
    times faster on the CPU than ``take`` with 64-bit ones.
    """
    n = lut.shape[0]
    slope = lut[1:] - lut[:-1]
    lo, hi = 10.0 ** origin, 10.0 ** (origin + step * (n - 1))
    if inplace:
        idx = x.clamp_(lo, hi).log10_().sub_(origin).div_(step)
    else:
        idx = (torch.log10(x.clamp(lo, hi)) - origin) / step
    # idx >= 0 up to rounding, so truncation is the floor wherever the clamp does not decide
    i0 = idx.detach().to(torch.int32).clamp_(0, n - 2)
    flat = i0.view(-1)
    lo_val = lut.index_select(0, flat).view(i0.shape)
    sl_val = slope.index_select(0, flat).view(i0.shape)
    if inplace:
        return idx.sub_(i0.to(idx.dtype)).mul_(sl_val).add_(lo_val)
    return lo_val + (idx - i0.to(idx.dtype)) * sl_val
