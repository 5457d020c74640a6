"""fusion.json's report of the filter: biases, noise, innovation and NIS statistics, gating, gaps."""
from __future__ import annotations

import numpy as np
from scipy.special import chdtri

from ._epoch_loop import take_compile_seconds
from ._filter import MODELS
from ._state import IBA, IBG


def _optical_gaps(t_updates, nominal_period, t_first, t_last) -> list:
    """Intervals without an accepted optical update longer than 2.5 frame periods."""
    tu = np.concatenate([[t_first], np.asarray(t_updates, float), [t_last]])
    d = np.diff(tu)
    big = np.flatnonzero(d > 2.5 * nominal_period)
    return [{"t_start": float(tu[i]), "t_end": float(tu[i + 1]), "duration_s": float(d[i])} for i in big]


def _chi2_fraction(nis, dof, prob=0.95) -> float | None:
    """Fraction of the updates whose NIS lies inside the central ``prob`` chi-square band."""
    m = dof > 0
    if not m.any():
        return None
    d = dof[m]
    if np.issubdtype(d.dtype, np.integer):      # a few distinct dof: each one's quantiles once (24 ms per update)
        k = np.arange(1, int(d.max()) + 1, dtype=d.dtype)
        lo, hi = chdtri(k, 1 - (1 - prob) / 2)[d - 1], chdtri(k, (1 - prob) / 2)[d - 1]
    else:
        lo, hi = chdtri(d, 1 - (1 - prob) / 2), chdtri(d, (1 - prob) / 2)
    return float(np.mean((nis[m] >= lo) & (nis[m] <= hi)))


def _rms(x) -> np.ndarray:
    """``sqrt(nanmean(x**2, axis=0))`` of ``x (K, m)``, overwriting ``x`` (the same sums as nanmean's,
    without its three temporary copies: 60 MB at the end of an hour's fusion)."""
    np.square(x, out=x)
    missing = np.isnan(x)
    x[missing] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):          # a column without a value: NaN
        return np.sqrt(np.sum(x, axis=0) / np.sum(~missing, axis=0))


def filter_report(ekf, fwd, states, noise, period, causal) -> dict:
    """fusion.json's filter sections: biases, noise, innovations, gating, optical gaps, clipping."""
    has = fwd.dof > 0
    sd = np.sqrt(fwd.P_diag[-1].astype(float))
    nu = fwd.innov.get("nu")
    rms = None
    if nu is not None:
        ok = fwd.innov["ok"]
        good = nu[ok] if ok.shape == nu.shape[:ok.ndim] else nu.copy()
        rms = _rms(good.reshape(-1, nu.shape[-1])) if good.size else None
    kind = fwd.innov.get("kind")
    model = MODELS.get(kind)
    n_obs, n_gated = int(fwd.n_obs.sum()), int(fwd.n_gated.sum())
    meas_noise = model.noise_report(ekf) if model is not None else {}
    compile_s = take_compile_seconds()
    compiled = {"compile": {"seconds": compile_s, "note": "numba compiled the filter kernels (or loaded them from "
                            "its cache) in this run, included in the timing; later runs reuse them"}} if compile_s else {}
    return {
        **compiled,
        "biases": {
            "gyro_rad_s": states["bg"][-1], "accel_m_s2": states["ba"][-1],
            "gyro_initial_rad_s": fwd.bg[0], "accel_initial_m_s2": fwd.ba[0],
            "gyro_sigma_rad_s": sd[IBG], "accel_sigma_m_s2": sd[IBA],
            "estimate": "forward filter (final)" if causal else "smoothed (final)",
        },
        "noise": {"gyro_noise_density": ekf.gyro_noise, "accel_noise_density": ekf.accel_noise,
                  "gyro_bias_walk": ekf.gyro_walk, "accel_bias_walk": ekf.accel_walk,
                  "imu_noise_source": noise["source"], **meas_noise},
        "innovations": {
            "kind": kind, "unit": model.unit if model is not None else None, "updates": int(has.sum()),
            "rms_accepted": rms,
            "nis_per_dof": float(fwd.nis[has].sum() / fwd.dof[has].sum()) if has.any() else None,
            "nis_mean": float(fwd.nis[has].mean()) if has.any() else None,
            "dof_mean": float(fwd.dof[has].mean()) if has.any() else None,
            "nis_within_95": _chi2_fraction(fwd.nis, fwd.dof),
        },
        "gating": {"observations": n_obs, "rejected": n_gated, "labelled_by_filter": fwd.associated,
                   "rejected_fraction": n_gated / n_obs if n_obs else 0.0,
                   "gate_probability": ekf.gate_prob, "covariance_reopened": fwd.recoveries},
        "optical_gaps": _optical_gaps(fwd.t[has], period, fwd.t[0], fwd.t[-1])[:1000],
        "clipped": {"samples": int(np.sum(fwd.grid.clipped & fwd.grid.original))},
        "epochs": len(fwd.t),
    }
