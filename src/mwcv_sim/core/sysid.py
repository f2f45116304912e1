"""System identification of the ROMWCV heading model (thesis ch.7): ARX, ARMAX and OE/TF.

Thesis Sec. 7.3-7.5 fits ARX (eq. 7-3), ARMAX (eq. 7-4) and transfer-function (eq. 7-5/7-6)
models with MATLAB's System Identification Toolbox, per wheel (SISO) and as MISO, reports the
fit to unseen validation data (Tables 7-1..7-3) and publishes the continuous MISO TF model
that :mod:`mwcv_msgs_py.plant_model` simulates. This module is the Python replacement, written by
hand (docs/sim.md: the PyPI candidates SIPPY/``sippy-unipi``, ``harold``, ``nfoursid`` and
``sysidentpy`` were checked and do not fit).

Model structures (``q^-1`` the delay operator, ``m`` inputs, ``c`` an output offset - the
initial yaw, since the plant's heading is ``yaw0 + psi``):

* ARX:   ``A(q) (y - c) = sum_i B_i(q) u_i + e``           - linear least squares.
* ARMAX: ``A(q) (y - c) = sum_i B_i(q) u_i + C(q) e``      - extended least squares
  (pseudo-linear regression) for a start, then prediction-error minimisation
  (``scipy.optimize.least_squares``) of ``e = (A (y - c) - sum B_i u_i) / C``.
* OE (the thesis's "TF"): ``y = c + sum_i B_i(q)/F_i(q) u_i + e`` with one denominator per
  input (MATLAB ``tfest``/``oe`` MISO form) - nonlinear least squares on the simulation
  error, started from a high-order MISO ARX model reduced per channel, with stable-pole
  projection (unstable roots of ``F_i`` reflected into the unit circle and refitted).

``B_i(q) = b_1 q^-nk + ... + b_nb q^-(nk+nb-1)``. Fit (MATLAB ``compare``, the tables' number):
``100 (1 - ||y - y_sim|| / ||y - mean(y)||)`` on the validation samples, ``y_sim`` the model's
simulation from rest at the start of the record (the validation part is never used to fit).

Continuous models: exact inverse of the zero-order hold, ``[A B; 0 0] = logm([Ad Bd; 0 I]) /
Ts`` per channel (requires ``nk = 1`` and no discrete pole on the negative real axis).
"""
from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

WHEEL_NAMES = ("r1", "r2", "l1", "l2")


# ----------------------------------------------------------------------------- helpers
def single_blas_thread(fn):
    """Run with one BLAS thread: these least-squares problems are small (N x ~50), and
    multi-threaded OpenBLAS on a shared 2-core machine made them ~50x slower (measured)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


def fit_percent(y, y_hat) -> float:
    """Normalised RMS fit [%]: ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` (MATLAB ``compare``)."""
    y = np.asarray(y, dtype=float)
    den = np.linalg.norm(y - y.mean())
    if den == 0.0:
        raise ValueError("fit_percent: the output is constant (no variation to explain)")
    return float(100.0 * (1.0 - np.linalg.norm(y - np.asarray(y_hat, dtype=float)) / den))


def _lagged(x: np.ndarray, lags: range) -> np.ndarray:
    """Columns x[t - l] for l in lags (zero before the start)."""
    N = x.size
    out = np.zeros((N, len(lags)))
    for j, l in enumerate(lags):
        out[l:, j] = x[:N - l]
    return out


def stabilize(poly: np.ndarray) -> np.ndarray:
    """Reflect the roots of a monic polynomial in q^-1 outside the unit circle to 1/conj."""
    poly = np.asarray(poly, dtype=float)
    if poly.size <= 1:
        return poly
    r = np.roots(poly)
    bad = np.abs(r) >= 1.0
    if not np.any(bad):
        return poly
    r[bad] = 1.0 / np.conj(r[bad]) * 0.999
    return np.real(np.poly(r))


def is_stable(poly: np.ndarray) -> bool:
    poly = np.asarray(poly, dtype=float)
    return poly.size <= 1 or bool(np.all(np.abs(np.roots(poly)) < 1.0))


@dataclass(frozen=True)
class Orders:
    """Model orders: ``na`` (A), ``nb`` (each B_i), ``nc`` (C), ``nf`` (each F_i), ``nk`` delay."""

    na: int = 2
    nb: int = 2
    nc: int = 2
    nf: int = 2
    nk: int = 1

    def __post_init__(self) -> None:
        for name, lo, hi in (("na", 0, 20), ("nb", 1, 20), ("nc", 0, 20), ("nf", 0, 20), ("nk", 0, 50)):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and lo <= v <= hi):
                raise ValueError(f"order {name} = {v!r} out of range [{lo}, {hi}]")

    @classmethod
    def parse(cls, text: str) -> "Orders":
        """'na=2,nb=2,nk=1' -> Orders (unnamed keys keep their defaults)."""
        kw = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            k, sep, v = part.partition("=")
            if not sep or k.strip() not in cls.__dataclass_fields__:
                raise ValueError(f"--orders: '{part}' is not one of na=, nb=, nc=, nf=, nk=")
            try:
                kw[k.strip()] = int(v)
            except ValueError:
                raise ValueError(f"--orders: {k.strip()} must be an integer, got '{v}'") from None
        return cls(**kw)


# ----------------------------------------------------------------------------- the model
@dataclass
class DiscreteModel:
    """An identified discrete MISO model (polynomials in q^-1, leading coefficient 1).

    ``B[i]`` includes the ``nk`` leading zeros. ARX/ARMAX: ``F[i] = A`` for every input (common
    denominator); OE: ``A = [1]``, ``C = [1]``.
    """

    kind: str  # "arx" | "armax" | "oe"
    ts_s: float
    nk: int
    A: np.ndarray
    B: list
    C: np.ndarray
    F: list
    offset: float
    cost: float = float("nan")  # mean squared residual on the estimation data
    param_std: np.ndarray | None = None  # standard errors of the free parameters (OE: per channel b, f)
    info: dict = field(default_factory=dict)

    @property
    def n_inputs(self) -> int:
        return len(self.B)

    def channel(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) of input i, polynomials in q^-1."""
        return np.asarray(self.B[i], dtype=float), np.asarray(self.F[i], dtype=float)

    def simulate(self, U) -> np.ndarray:
        """Simulated output from rest for inputs ``U`` (N x m)."""
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if U.shape[1] != self.n_inputs and U.shape[0] == self.n_inputs:
            U = U.T
        y = np.full(U.shape[0], self.offset)
        for i in range(self.n_inputs):
            b, f = self.channel(i)
            y += signal.lfilter(b, f, U[:, i])
        return y

    def predict(self, y, U) -> np.ndarray:
        """One-step-ahead prediction ``y - e`` (ARX/ARMAX innovations; OE = simulation)."""
        if self.kind == "oe":
            return self.simulate(U)
        y = np.asarray(y, dtype=float)
        U = np.atleast_2d(np.asarray(U, dtype=float))
        v = signal.lfilter(self.A, [1.0], y - self.offset)
        for i in range(self.n_inputs):
            v -= signal.lfilter(self.B[i], [1.0], U[:, i])
        e = signal.lfilter([1.0], self.C, v)
        return y - e

    def to_continuous(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (num, den) in descending powers of s of input i: exact ZOH inverse."""
        return d2c_zoh(*self.channel(i), self.ts_s)

    def dc_gain(self, i: int) -> float:
        b, f = self.channel(i)
        return float(np.sum(b) / np.sum(f))


def d2c_zoh(b_q: np.ndarray, f_q: np.ndarray, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous transfer function whose zero-order-hold discretisation is ``B(q)/F(q)``.

    ``b_q``, ``f_q``: coefficients in q^-1 (``f_q[0] = 1``, ``b_q[0] = 0``: one sample delay).
    Returns ``(num, den)`` in descending powers of s, ``den`` monic, leading numerator zeros
    removed. Raises ValueError when no real continuous equivalent exists (a discrete pole at
    0 or on the negative real axis, or more than one sample of delay).
    """
    b = np.trim_zeros(np.asarray(b_q, dtype=float), "b")
    f = np.asarray(f_q, dtype=float)
    if b.size == 0 or b[0] != 0.0:
        raise ValueError("d2c_zoh: the numerator needs exactly one sample of delay (nk = 1)")
    if b.size > 1 and b[1] == 0.0:
        raise ValueError("d2c_zoh: more than one sample of delay (nk > 1) has no finite-order "
                         "continuous ZOH equivalent; use nk = 1")
    L = max(b.size, f.size)
    num = np.pad(b, (0, L - b.size))
    den = np.pad(f, (0, L - f.size))
    with warnings.catch_warnings():  # the structurally zero leading numerator term
        warnings.simplefilter("ignore", signal.BadCoefficients)
        Ad, Bd, Cd, Dd = signal.tf2ss(num, den)
    n = Ad.shape[0]
    if n == 0:
        raise ValueError("d2c_zoh: static model")
    ev = np.linalg.eigvals(Ad)
    if np.any(np.abs(ev) < 1e-12) or np.any((np.abs(ev.imag) < 1e-12) & (ev.real < 0.0)):
        raise ValueError(f"d2c_zoh: discrete poles {ev} include 0 or the negative real axis: no "
                         "real continuous ZOH equivalent (choose other orders or a longer Ts)")
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = Ad, Bd
    M[n, n] = 1.0
    Lm = linalg.logm(M) / ts_s
    if np.max(np.abs(np.imag(Lm))) > 1e-8 * max(1.0, np.max(np.abs(Lm))):
        raise ValueError("d2c_zoh: complex matrix logarithm (no real continuous equivalent)")
    Lm = np.real(Lm)
    with warnings.catch_warnings():  # the structurally zero leading numerator term
        warnings.simplefilter("ignore", signal.BadCoefficients)
        num_s, den_s = signal.ss2tf(Lm[:n, :n], Lm[:n, n:], Cd, Dd)
    num_s, den_s = np.atleast_1d(num_s[0]), np.atleast_1d(den_s)
    num_s, den_s = num_s / den_s[0], den_s / den_s[0]
    scale = max(np.max(np.abs(num_s)), 1e-300)
    k = 0
    while k < num_s.size - 1 and abs(num_s[k]) < 1e-9 * scale:
        k += 1
    return num_s[k:], den_s


# ----------------------------------------------------------------------------- estimators
def _check(y, U):
    y = np.asarray(y, dtype=float).reshape(-1)
    U = np.asarray(U, dtype=float)
    if U.ndim == 1:
        U = U[:, None]
    if U.shape[0] != y.size:
        raise ValueError(f"inputs have {U.shape[0]} samples, the output {y.size}")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(U))):
        raise ValueError("identification data must be finite")
    return y, U


def _arx_regressors(y, U, na, nb, nk):
    cols = [-_lagged(y, range(1, na + 1))] if na else []
    for i in range(U.shape[1]):
        cols.append(_lagged(U[:, i], range(nk, nk + nb)))
    cols.append(np.ones((y.size, 1)))
    return np.hstack(cols)


def _unpack_arx(theta, na, nb, nk, m):
    A = np.concatenate([[1.0], theta[:na]])
    B = [np.concatenate([np.zeros(nk), theta[na + i * nb: na + (i + 1) * nb]]) for i in range(m)]
    d = theta[na + m * nb]
    return A, B, d


@single_blas_thread
def fit_arx(y, U, orders: Orders, ts_s: float) -> DiscreteModel:
    """MISO ARX by linear least squares (thesis eq. 7-3)."""
    y, U = _check(y, U)
    o = orders
    Phi = _arx_regressors(y, U, o.na, o.nb, o.nk)
    start = max(o.na, o.nk + o.nb - 1)
    theta, *_ = np.linalg.lstsq(Phi[start:], y[start:], rcond=None)
    A, B, d = _unpack_arx(theta, o.na, o.nb, o.nk, U.shape[1])
    c = d / np.sum(A) if abs(np.sum(A)) > 1e-12 else 0.0
    e = y[start:] - Phi[start:] @ theta
    return DiscreteModel("arx", ts_s, o.nk, A, B, np.array([1.0]), [A] * U.shape[1], float(c),
                         float(np.mean(e ** 2)))


@single_blas_thread
def fit_armax(y, U, orders: Orders, ts_s: float, els_iterations: int = 10) -> DiscreteModel:
    """MISO ARMAX (thesis eq. 7-4): extended least squares, then prediction-error minimisation."""
    y, U = _check(y, U)
    o = orders
    m = U.shape[1]
    base = fit_arx(y, U, Orders(o.na, o.nb, 0, o.nf, o.nk), ts_s)
    if o.nc == 0:
        base.kind = "armax"
        return base
    start = max(o.na, o.nk + o.nb - 1, o.nc)
    Phi0 = _arx_regressors(y, U, o.na, o.nb, o.nk)
    e = y - Phi0 @ np.concatenate([base.A[1:], *[b[o.nk:] for b in base.B], [base.offset * np.sum(base.A)]])
    theta = None
    for _ in range(els_iterations):  # pseudo-linear regression
        Phi = np.hstack([Phi0, _lagged(e, range(1, o.nc + 1))])
        theta, *_ = np.linalg.lstsq(Phi[start:], y[start:], rcond=None)
        Cp = stabilize(np.concatenate([[1.0], theta[-o.nc:]]))
        theta[-o.nc:] = Cp[1:]
        e = y - Phi @ theta
    n_ab = o.na + m * o.nb + 1

    def unpack(th):
        A, B, d = _unpack_arx(th[:n_ab], o.na, o.nb, o.nk, m)
        return A, B, d, np.concatenate([[1.0], th[n_ab:]])

    def resid(th):
        A, B, d, Cp = unpack(th)
        v = signal.lfilter(A, [1.0], y) - d
        for i in range(m):
            v -= signal.lfilter(B[i], [1.0], U[:, i])
        if not is_stable(Cp):
            Cp = stabilize(Cp)
        return signal.lfilter([1.0], Cp, v)[start:]

    sol = least_squares(resid, theta, method="lm", x_scale="jac")
    th = sol.x.copy()
    A, B, d, Cp = unpack(th)
    if not is_stable(Cp):  # projection: reflect, refit
        th[n_ab:] = stabilize(Cp)[1:]
        sol = least_squares(resid, th, method="lm", x_scale="jac")
        A, B, d, Cp = unpack(sol.x)
        Cp = stabilize(Cp)
    c = d / np.sum(A) if abs(np.sum(A)) > 1e-12 else 0.0
    return DiscreteModel("armax", ts_s, o.nk, A, B, Cp, [A] * m, float(c),
                         float(np.mean(sol.fun ** 2)), info={"nfev": sol.nfev})


def _oe_siso_init(u, x, nb, nf, nk):
    """ARX (nf, nb) on a noise-free channel response x: consistent start for the OE fit."""
    cols = ([-_lagged(x, range(1, nf + 1))] if nf else []) + [_lagged(u, range(nk, nk + nb))]
    Phi = np.hstack(cols)
    start = max(nf, nk + nb - 1)
    th, *_ = np.linalg.lstsq(Phi[start:], x[start:], rcond=None)
    F = stabilize(np.concatenate([[1.0], th[:nf]]))
    b = np.concatenate([np.zeros(nk), th[nf:]])
    return b, F


@single_blas_thread
def fit_oe(y, U, orders: Orders, ts_s: float, init_order: int = 10, sm_iterations: int = 4) -> DiscreteModel:
    """MISO output-error model ``y = c + sum B_i/F_i u_i + e`` (the thesis's TF model).

    Start: a MISO ARX of order ``init_order`` (common denominator, it fits the sum of the
    channels well) refined by ``sm_iterations`` Steiglitz-McBride prefiltering steps (which
    remove the ARX noise bias), each channel's response simulated from it and reduced to
    (nb, nf) by an ARX fit on that noise-free response; then Levenberg-Marquardt with the
    analytic Jacobian on the simulation error of all channels together, with stable-pole
    projection.
    """
    y, U = _check(y, U)
    o = orders
    m = U.shape[1]
    nb, nf, nk = o.nb, o.nf, o.nk
    ho = Orders(max(init_order, nf), max(init_order, nb), 0, 0, nk)
    hi = fit_arx(y, U, ho, ts_s)
    A_hi, B_hi = stabilize(hi.A), hi.B
    for _ in range(sm_iterations):  # Steiglitz-McBride: prefilter by 1/A, refit (removes ARX bias)
        pre = fit_arx(signal.lfilter([1.0], A_hi, y),
                      np.column_stack([signal.lfilter([1.0], A_hi, U[:, i]) for i in range(m)]), ho, ts_s)
        A_hi, B_hi = stabilize(pre.A), pre.B
    sim = sum(signal.lfilter(B_hi[i], A_hi, U[:, i]) for i in range(m))
    offset0 = float(np.mean(y - sim))
    theta = []
    for i in range(m):
        x = signal.lfilter(B_hi[i], A_hi, U[:, i])
        b, F = _oe_siso_init(U[:, i], x, nb, nf, nk)
        theta += [*b[nk:], *F[1:]]
    theta.append(offset0)
    theta = np.array(theta)
    per = nb + nf

    def unpack(th):
        B, F = [], []
        for i in range(m):
            p = th[i * per:(i + 1) * per]
            B.append(np.concatenate([np.zeros(nk), p[:nb]]))
            F.append(np.concatenate([[1.0], p[nb:]]))
        return B, F, th[m * per]

    def resid(th):
        B, F, c = unpack(th)
        ys = np.full(y.size, c)
        for i in range(m):
            f = F[i] if is_stable(F[i]) else stabilize(F[i])
            ys += signal.lfilter(B[i], f, U[:, i])
        return ys - y

    def shift(x, k):
        return np.concatenate([np.zeros(k), x[:x.size - k]]) if k else x

    def jac(th):
        """Analytic: d y/d b_j = q^-(nk+j-1) u / F, d y/d f_j = -q^-j (B/F u) / F."""
        B, F, _c = unpack(th)
        J = np.empty((y.size, th.size))
        for i in range(m):
            f = F[i] if is_stable(F[i]) else stabilize(F[i])
            su = signal.lfilter([1.0], f, U[:, i])
            sx = signal.lfilter([1.0], f, signal.lfilter(B[i], f, U[:, i]))
            for j in range(nb):
                J[:, i * per + j] = shift(su, nk + j)
            for j in range(nf):
                J[:, i * per + nb + j] = -shift(sx, j + 1)
        J[:, -1] = 1.0
        return J

    sol = None
    for _attempt in range(3):
        sol = least_squares(resid, theta, jac=jac, method="lm", x_scale="jac")
        B, F, c = unpack(sol.x)
        if all(is_stable(f) for f in F):
            break
        theta = sol.x.copy()
        for i in range(m):  # projection of the unstable channels, then refit
            theta[i * per + nb:(i + 1) * per] = stabilize(F[i])[1:]
    B, F, c = unpack(sol.x)
    F = [stabilize(f) for f in F]
    N, p = y.size, sol.x.size
    mse = float(np.mean(sol.fun ** 2))
    try:  # Cramer-Rao / asymptotic standard errors: sigma^2 (J^T J)^-1
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * (np.sum(sol.fun ** 2) / max(N - p, 1))
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        std = None
    return DiscreteModel("oe", ts_s, nk, np.array([1.0]), B, np.array([1.0]), F, float(c), mse,
                         std, info={"nfev": sol.nfev, "theta": sol.x.copy()})


FITTERS = {"arx": fit_arx, "armax": fit_armax, "oe": fit_oe}


# ----------------------------------------------------------------------------- the workflow
@dataclass
class IdentificationResult:
    ts_s: float
    n_estimation: int
    n_validation: int
    models: dict  # (kind, channel) -> DiscreteModel; channel "miso" or a wheel index
    fits: dict  # kind -> {"r1": %, ..., "miso": %} on validation data
    orders: Orders


@single_blas_thread
def identify(y, U, ts_s: float, orders: Orders | None = None, split: float = 0.5,
             kinds=("arx", "armax", "oe"), names=WHEEL_NAMES) -> IdentificationResult:
    """Fit every model structure per channel (SISO) and as MISO; fits on validation data.

    The first ``split`` of the record estimates, the rest validates. SISO models see one
    wheel's command only, so the other three act as unmeasured disturbances (as when the
    thesis fits each wheel separately); the MISO fit is the one that measures the model.
    """
    y, U = _check(y, U)
    orders = orders or Orders()
    if not 0.1 <= split <= 0.9:
        raise ValueError(f"split must be in [0.1, 0.9], got {split}")
    N = y.size
    ne = int(round(split * N))
    if ne < 10 * (orders.na + orders.nb * U.shape[1] + orders.nc + 2) or N - ne < 20:
        raise ValueError(f"too few samples ({N}) for these orders and split {split}")
    models, fits = {}, {}
    for kind in kinds:
        if kind not in FITTERS:
            raise ValueError(f"unknown model structure '{kind}' (arx, armax, oe)")
        fits[kind] = {}
        for ch in [*range(U.shape[1]), "miso"]:
            Ui = U if ch == "miso" else U[:, [ch]]
            mdl = FITTERS[kind](y[:ne], Ui[:ne], orders, ts_s)
            models[(kind, ch)] = mdl
            fits[kind][ch if ch == "miso" else names[ch]] = fit_percent(y[ne:], mdl.simulate(Ui)[ne:])
    return IdentificationResult(ts_s, ne, N - ne, models, fits, orders)


def _yaml_float(v: float) -> str:
    """A float literal that YAML 1.1 (PyYAML, rcl) reads back as a float: '1.0e-05', '2.0'."""
    s = f"{float(v):.10g}"
    if "e" in s:
        mant, ex = s.split("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{int(ex):+d}"
    return s if ("." in s or "n" in s) else s + ".0"


def _yaml_list(a) -> str:
    return "[" + ", ".join(_yaml_float(v) for v in a) + "]"


def plant_yaml(model: DiscreteModel, names=WHEEL_NAMES, header: str = "") -> str:
    """The model's continuous channels in the plant's parameter-file form (``tf_<w>_num/den``)."""
    lines = [f"# {line}" for line in header.splitlines()] + ["/**:", "  ros__parameters:"]
    for i, w in enumerate(names):
        num, den = model.to_continuous(i)
        if not np.all(np.roots(den).real < 0.0):
            raise ValueError(f"identified channel {w} is unstable in continuous time: poles {np.roots(den)}")
        lines.append(f"    tf_{w}_num: {_yaml_list(num)}")
        lines.append(f"    tf_{w}_den: {_yaml_list(den)}")
    return "\n".join(lines) + "\n"
