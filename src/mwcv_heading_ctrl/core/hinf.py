"""H-infinity heading controllers (thesis ch.9): the published ones and a re-synthesis.

Each front wheel i has its own controller C_i(s) from the heading error e [deg] to u_i, designed
by the thesis for its own wheel alone (one SISO loop G_i C_i per wheel, eq. 9-6..9-13).

* :data:`PUBLISHED` - the four controllers as printed (eq. 9-7, 9-9, 9-11, 9-13).
* :data:`WEIGHTS` - the mixed-sensitivity weights they were designed with (eq. 9-6, 9-8,
  9-10, 9-12). **Gap decision:** each weight set prints "W_t" twice; the first is the weight on
  T and the second (``= 1``) is the control weight W_u. Evidence: python-control's ``mixsyn``
  with (W_p, W_u = 1, W_t) reproduces the published single-wheel loops (fast closed-loop pole
  within 1 %, T(jw) within 5 % below 100 rad/s: ``tests/unit/heading_ctrl/test_hinf.py``).
* :func:`synthesize` - ``control.mixsyn`` (SLICOT via slycot) per wheel, gamma per channel.
* :func:`reduced_channels` - the controllers with their very fast poles residualised
  (:func:`~mwcv_heading_ctrl.core.lti.residualize_fast`, default above 5 000 rad/s).

Gap decision (sample time): the published poles at 8 006, 11 380 and 13 050 rad/s (and the
7e8-2.3e10 rad/s poles of the re-synthesis) are far beyond any sample rate of the node:
discretised as they are they act as an extra sample of delay (ZOH: the combined loop would need
dt < 8 ms) or as ringing poles near z = -1 (Tustin). They are residualised (DC gain kept;
continuous-loop margins move from GM 1.40 / PM 29.7 deg to GM 1.42 / PM 30.2 deg). R2's poles at
269 and 1 925 rad/s are kept: residualising them too changes the combined loop (PM 15 deg at a
1 000 rad/s cutoff). The remainder is discretised by **Tustin** (the designs module's default):
with it the published and the re-synthesised banks, alike below 1 000 rad/s, give alike sampled
loops (stable for dt < 4.1 / 4.2 ms with one sample of delay, so the node runs them at 500 Hz).
ZOH would give 16 ms for the published bank and 1.6 ms for ours, a difference due only to how
ZOH maps R2's 1 925 rad/s pole, above every Nyquist frequency considered. The sampled loop of all
four wheels together is what the node checks (:mod:`~mwcv_heading_ctrl.core.analysis`).

The four loops acting together are a different loop from any of the four single-wheel designs:
``psi = sum_i G_i C_i e``. Its stability and margins are evaluated on the combined loop only.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS

from .lti import SS, as_ss, residualize_fast

#: eq. 9-7 (R1), 9-9 (R2), 9-11 (L1), 9-13 (L2): (numerator, denominator), descending powers.
PUBLISHED: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "r1": ((-3.58e04, -6307.0, -4736.0), (1.0, 8006.0, 1664.0, 11.26)),
    "r2": ((6.986e04, 2.71e04, 2.165e04), (1.0, 2195.0, 5.189e05, 259.5)),
    "l1": ((4.707e04, 1.277e04, 5097.0), (1.0, 1.138e04, 341.8, 2.279)),
    "l2": ((4.798e04, 2.63e04, 1.385e04), (1.0, 1.305e04, 1455.0, 0.1453)),
}

#: eq. 9-6, 9-8, 9-10, 9-12: W_p (on S) and W_t (on T); W_u = 1 (see the module docstring).
WEIGHTS: dict[str, dict[str, tuple[tuple[float, ...], tuple[float, ...]]]] = {
    "r1": {"wp": ((1.0, 105.0), (1.5, 0.0105)), "wt": ((0.03, 1.2), (10.0, 2.0))},
    "r2": {"wp": ((1.0, 7.5), (1.5, 0.00075)), "wt": ((0.05, 1.0), (7.0, 2.0))},
    "l1": {"wp": ((1.0, 150.0), (1.5, 0.015)), "wt": ((0.2, 3.25), (8.35, 2.5))},
    "l2": {"wp": ((1.0, 1100.0), (11.0, 0.0011)), "wt": ((1.0, 1.75), (10.21, 1.0))},
}

#: Default residualisation cutoff [rad/s] (see the module docstring).
DEFAULT_CUTOFF_RADPS = 5000.0


@dataclass(frozen=True)
class Synthesis:
    """One wheel's mixed-sensitivity synthesis."""

    wheel: str
    controller: SS  # full-order continuous (A, B, C, D), u = K e
    gamma: float  # H-infinity norm of [W_p S; W_u K S; W_t T] reached


def synthesize(wheel: str, plant_tf=None, wp=None, wt=None, wu: float = 1.0) -> Synthesis:
    """Mixed-sensitivity H-infinity synthesis for one wheel with python-control's ``mixsyn``.

    Parameters
    ----------
    wheel : 'r1' | 'r2' | 'l1' | 'l2'
    plant_tf, wp, wt : (num, den)
        The wheel's plant G_i and the weights on S and T (default: thesis Sec. 7.5 and
        eq. 9-6..9-12).
    wu : float
        Constant control weight (thesis: 1).

    Returns
    -------
    Synthesis with the controller in the convention ``u = K (r - y)`` and the gamma reached.
    """
    if wheel not in WHEELS:
        raise ValueError(f"wheel must be one of {WHEELS}, got '{wheel}'")
    import control as ct
    g = ct.ss(ct.tf(*(plant_tf or THESIS_TFS[wheel])))
    w1 = ct.ss(ct.tf(*(wp or WEIGHTS[wheel]["wp"])))
    w3 = ct.ss(ct.tf(*(wt or WEIGHTS[wheel]["wt"])))
    w2 = ct.ss([], [], [], [[float(wu)]])
    try:
        K, _cl, info = ct.mixsyn(g, w1=w1, w2=w2, w3=w3)
    except Exception as exc:  # slycot raises its own error types
        raise ValueError(f"H-infinity synthesis for wheel {wheel} failed: {exc}") from exc
    return Synthesis(wheel, as_ss(K), float(info[0]))


def _cache_path(wu: float) -> Path | None:
    """Cache file of the syntheses, keyed by plant, weights, W_u and library versions."""
    try:
        import control
        import slycot
    except ImportError:
        return None
    key = repr((THESIS_TFS, WEIGHTS, float(wu), control.__version__, slycot.__version__)).encode()
    root = Path(os.environ.get("MWCV_CACHE_DIR", Path.home() / ".cache" / "mwcv"))
    return root / f"hinf_synth_{hashlib.sha256(key).hexdigest()[:16]}.npz"


@lru_cache(maxsize=8)
def _synthesize_all(wu: float) -> tuple[Synthesis, ...]:
    path = _cache_path(wu)
    if path is not None and path.is_file():
        try:
            with np.load(path) as z:
                return tuple(Synthesis(w, tuple(z[f"{w}_{m}"] for m in "ABCD"), float(z[f"{w}_gamma"]))
                             for w in WHEELS)
        except (OSError, KeyError, ValueError):
            pass  # unreadable cache: synthesise again
    out = tuple(synthesize(w, wu=wu) for w in WHEELS)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, **{f"{s.wheel}_{m}": a for s in out for m, a in zip("ABCD", s.controller)},
                     **{f"{s.wheel}_gamma": s.gamma for s in out})
            os.replace(tmp, path)
        except OSError:
            pass  # read-only home: no cache
    return out


def synthesized(wu: float = 1.0) -> list[Synthesis]:
    """The four syntheses with the thesis weights.

    ``mixsyn`` takes 2-10 s for the four wheels on this (shared, 2-core) machine, so the result
    is cached in memory and on disk (``$MWCV_CACHE_DIR``, default ``~/.cache/mwcv``), keyed by the
    plant, the weights and the python-control/slycot versions; :func:`synthesize` always
    recomputes.
    """
    return list(_synthesize_all(float(wu)))


def reduced_channels(source: str, cutoff_radps: float = DEFAULT_CUTOFF_RADPS) -> list[SS]:
    """The four continuous controllers (R1 R2 L1 L2) with poles above ``cutoff_radps`` residualised.

    ``source``: 'published' (eq. 9-7..9-13) or 'synth' (:func:`synthesized`).
    """
    if source == "published":
        full = [as_ss(PUBLISHED[w]) for w in WHEELS]
    elif source == "synth":
        full = [s.controller for s in synthesized()]
    else:
        raise ValueError(f"H-infinity source must be 'published' or 'synth', got '{source}'")
    return [residualize_fast(c, cutoff_radps) for c in full]


def poles(ss: SS) -> np.ndarray:
    return np.linalg.eigvals(ss[0]) if ss[0].size else np.zeros(0)
