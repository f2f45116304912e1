"""The heading controllers by name: one factory the node, the evaluation and the tests share.

Every design gives

* ``make(dt_s, limit)`` - a controller with ``step(ref_deg, meas_deg) -> u (4,)``, ``reset()``,
  ``reset_bumpless(u_applied, ref_deg, meas_deg)`` and a ``saturated`` flag;
* ``linear_at(dt_s)`` - the discrete linear (A, B, C, D) from the heading error [deg] to the four
  commands at sample time dt_s, for :mod:`~mwcv_heading_ctrl.core.analysis` (the fuzzy
  controllers: their local linearisation at e = 0).

Names: ``pid`` (Table 8-1), ``fuzzy`` (Sec. 8.2, our breakpoints), ``hinf_published``
(eq. 9-7..9-13), ``hinf_synth`` (re-synthesis from eq. 9-6..9-12 with python-control), ``alloc``
(beyond the thesis: virtual PI with min-max allocation and anti-windup, respects the limit by
construction), ``mpc`` (beyond the thesis, issue 21: linear MPC on the ch.7 model with the limit
as box constraints, Kalman observer with an output disturbance, ``alloc`` as the fallback of a
failed or late solve; :mod:`.mpc`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from mwcv_msgs_py.plant_model import PlantModel

from . import hinf
from .allocation import AllocatedPid, AllocGains
from .analysis import max_stable_dt
from .fuzzy import FuzzyBank, FuzzyMaps, load_design
from .lti import LtiBank, discretize_bank
from .pid import TABLE_8_1, PidBank, PidGains

CONTROLLERS = ("pid", "fuzzy", "hinf_published", "hinf_synth", "alloc", "mpc")

#: Options of each design (the node's parameters carry the same names).
DEFAULTS: dict[str, Any] = {
    "kp": list(TABLE_8_1["kp"]), "ki": list(TABLE_8_1["ki"]), "kd": list(TABLE_8_1["kd"]),
    "derivative_filter_s": 0.2,
    # 2-DOF PID setpoint weights, b = c = 1 chosen by measurement (core/pid.py, docs/controllers.md)
    "pid_b": 1.0, "pid_c": 1.0,
    "fuzzy_design": "",
    "hinf_reduce_above_radps": hinf.DEFAULT_CUTOFF_RADPS,
    "hinf_discretization": "tustin",
    "alloc_kp": 15.0, "alloc_ki": 15.0, "alloc_kd": 0.0, "alloc_derivative_filter_s": 0.05,
    "alloc_method": "minmax", "alloc_r2_lag_s": 2.0,
    # mpc: see MpcWeights (core/mpc.py) for the meaning; docs/controllers.md for the choice
    "mpc_horizon_steps": 20, "mpc_q": 1.0, "mpc_r": 1e-3, "mpc_s": 0.05, "mpc_rate_limit": 0.0,
    "mpc_sigma_u": 0.05, "mpc_sigma_d": 0.05, "mpc_sigma_y": 0.5, "mpc_time_budget_s": 0.005,
    "mpc_max_iter": 1000, "mpc_eps": 1e-4,
}


@dataclass
class Design:
    name: str
    make: Callable[[float, float], Any]
    linear_at: Callable[[float], tuple]
    info: dict[str, Any] = field(default_factory=dict)

    #: linear models of further controllers that can take over (mpc: its alloc fallback); the
    #: loop must be stable with each of them
    also_linear_at: tuple[Callable[[float], tuple], ...] = ()

    def max_stable_dt(self, delay_steps: int = 1, model: PlantModel | None = None) -> float:
        """Largest stable sample time of the sampled loop with all four wheels [s] (the least
        over the design and the controllers that can take over from it)."""
        return min(max_stable_dt(model or PlantModel(), f, delay_steps=delay_steps)
                   for f in (self.linear_at, *self.also_linear_at))


def build(name: str, **options) -> Design:
    """The design ``name`` with ``options`` (see :data:`DEFAULTS`); ValueError when unknown."""
    unknown = set(options) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown controller options {sorted(unknown)} (known: {sorted(DEFAULTS)})")
    o = {**DEFAULTS, **options}
    if name == "pid":
        gains = PidGains(o["kp"], o["ki"], o["kd"], tf_s=o["derivative_filter_s"], b=o["pid_b"], c=o["pid_c"])
        return Design(name, lambda dt, lim: PidBank(gains, dt, lim), lambda dt: PidBank(gains, dt).linear_ss())
    if name == "fuzzy":
        maps = FuzzyMaps(load_design(o["fuzzy_design"] or None))
        return Design(name, lambda dt, lim: FuzzyBank(maps, dt, lim), lambda dt: FuzzyBank(maps, dt).linear_ss(),
                      {"slopes_per_deg": maps.slopes().tolist()})
    if name in ("hinf_published", "hinf_synth"):
        cutoff = float(o["hinf_reduce_above_radps"])
        method = o["hinf_discretization"]
        if method not in ("zoh", "tustin"):
            raise ValueError(f"parameter 'hinf_discretization' must be 'tustin' or 'zoh', got '{method}'")
        if not cutoff > 0.0:
            raise ValueError(f"parameter 'hinf_reduce_above_radps' must be > 0, got {cutoff}")
        src = "published" if name == "hinf_published" else "synth"
        chans = hinf.reduced_channels(src, cutoff)
        info = {"orders": [c[0].shape[0] for c in chans], "cutoff_radps": cutoff, "discretization": method}
        if src == "synth":
            info["gamma"] = [s.gamma for s in hinf.synthesized()]

        def linear_at(dt: float, _c=chans, _m=method):
            return discretize_bank(_c, dt, _m)

        return Design(name, lambda dt, lim: LtiBank(linear_at(dt), dt, lim), linear_at, info)
    if name in ("alloc", "mpc"):
        from .allocation import ALLOCATIONS
        if o["alloc_method"] not in ALLOCATIONS:
            raise ValueError(f"parameter 'alloc_method' must be one of {', '.join(ALLOCATIONS)}, "
                             f"got '{o['alloc_method']}'")
        gains = AllocGains(o["alloc_kp"], o["alloc_ki"], o["alloc_kd"], o["alloc_derivative_filter_s"],
                           o["alloc_method"], o["alloc_r2_lag_s"])
        alloc_lin = lambda dt: AllocatedPid(gains, dt).linear_ss()  # noqa: E731
        if name == "alloc":
            return Design(name, lambda dt, lim: AllocatedPid(gains, dt, lim), alloc_lin, {"method": gains.method})
        from .mpc import MpcController, MpcWeights
        w = MpcWeights(**{k[4:]: o[k] for k in DEFAULTS if k.startswith("mpc_")})
        # the stability check: the unconstrained MPC with its observer, and the alloc fallback
        return Design(name, lambda dt, lim: MpcController(w, dt, lim, fallback_gains=gains),
                      lambda dt: MpcController(w, dt, solver=False).linear_ss(),
                      {"horizon_steps": w.horizon_steps, "time_budget_s": w.time_budget_s},
                      also_linear_at=(alloc_lin,))
    raise ValueError(f"parameter 'controller': unknown controller '{name}' (available: {', '.join(CONTROLLERS)})")


def infinite_or(limit: float | None) -> float:
    return np.inf if limit is None or limit <= 0 or not np.isfinite(limit) else float(limit)


class UnstableLoopError(ValueError):
    pass


def check_stability(design: Design, rate_hz: float, delay_steps: int) -> float:
    """Largest stable sample time [s]; UnstableLoopError when 1/rate_hz is not below it."""
    dt = 1.0 / rate_hz
    dmax = design.max_stable_dt(delay_steps=delay_steps)
    if dt >= dmax:
        raise UnstableLoopError(
            f"controller '{design.name}' at {rate_hz:g} Hz (dt {dt * 1e3:.2f} ms) gives an unstable loop on the "
            f"ch.7 plant with {delay_steps} step(s) of delay; the largest stable sample time is "
            f"{dmax * 1e3:.2f} ms (rate > {1.0 / dmax if dmax else math.inf:.1f} Hz)")
    return dmax
