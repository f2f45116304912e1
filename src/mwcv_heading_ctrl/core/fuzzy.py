"""Four Mamdani fuzzy heading controllers, one per front wheel (thesis Sec. 8.2).

Each FLC maps the heading error e [deg] (its only input) to its wheel's command u_i: FLC1 (R1)
with five membership functions NB N Z P PB, FLC2-4 (R2 L1 L2) with three, N Z P; triangular and
trapezoidal sets; min implication, max aggregation, centroid defuzzification on a grid of the
output universe.

Gap decisions (the thesis gives only the number and names of the sets):

* The breakpoints, universes and rule tables are ours, kept in a YAML design file
  (``mwcv_heading_ctrl/designs/fuzzy.yaml``, documented there and in docs/controllers.md). The
  rules are monotone in e with each wheel's output sign equal to the sign of its DC gain (R1
  negative); R2's output range is kept small because of its right-half-plane zero.
* The controllers are static maps of e, as the thesis describes them (no integral or
  derivative input). On this type-0 plant (finite DC gains) a static map leaves a steady-state
  error e_ss with ``sum_i G_i(0) f_i(e_ss) = r - e_ss``: the thesis's "zero steady-state error"
  cannot hold exactly; the evaluation reports what remains.
* Inputs outside the input universe are clamped to it (the usual FLC convention).
* Stability check: the node's sampled-loop check uses the local linearisation of the four maps
  around e = 0 (their slopes, :meth:`FuzzyBank.slopes`), i.e. a static gain per wheel. That
  proves local stability only; the step, sinusoid and disturbance simulations cover the large
  errors.

Evaluation is vectorised over the four controllers and over any number of inputs (numpy
broadcasting on an ``(inputs, 4, rules, grid)`` array, chunked): one control step of all four
FLCs costs a few tens of microseconds.
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mwcv_msgs_py.contract import WHEELS
_KINDS = {"tri": 3, "trap": 4}


def membership(kind: str, params, x) -> np.ndarray:
    """Membership grade of ``x`` in a triangular (a, b, c) or trapezoidal (a, b, c, d) set.

    Equal breakpoints make an open shoulder: a == b means grade 1 for every x <= b, c == d grade
    1 for every x >= c (so a triangle (a, a, c) is a left shoulder, not a right-angled triangle).
    """
    x = np.asarray(x, dtype=float)
    if kind == "tri":
        a, b, c = params
        a, b, c, d = a, b, b, c
    elif kind == "trap":
        a, b, c, d = params
    else:
        raise ValueError(f"membership function kind must be 'tri' or 'trap', got '{kind}'")
    with np.errstate(divide="ignore", invalid="ignore"):
        rise = np.where((x >= b) | (b <= a), 1.0, (x - a) / (b - a))
        fall = np.where((x <= c) | (d <= c), 1.0, (d - x) / (d - c))
    return np.clip(np.minimum(rise, fall), 0.0, 1.0)


@dataclass(frozen=True)
class FuzzySet:
    name: str
    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"fuzzy set {self.name}: kind must be 'tri' or 'trap', got '{self.kind}'")
        if len(self.params) != _KINDS[self.kind] or not np.all(np.isfinite(self.params)):
            raise ValueError(f"fuzzy set {self.name}: '{self.kind}' needs {_KINDS[self.kind]} finite breakpoints, "
                             f"got {list(self.params)}")
        if any(b < a for a, b in zip(self.params, self.params[1:])):
            raise ValueError(f"fuzzy set {self.name}: breakpoints must be non-decreasing, got {list(self.params)}")

    def __call__(self, x) -> np.ndarray:
        return membership(self.kind, self.params, x)


@dataclass(frozen=True)
class MamdaniFLC:
    """One single-input single-output Mamdani controller.

    Parameters
    ----------
    inputs, outputs : list of FuzzySet
        Sets on the error [deg] and on the command [plant input unit].
    rules : dict
        Input set name -> output set name (one rule per input set: "IF e is A THEN u is B").
    input_universe, output_universe : (lo, hi)
    resolution : int
        Grid points of the output universe used for the centroid.
    """

    name: str
    inputs: tuple[FuzzySet, ...]
    outputs: tuple[FuzzySet, ...]
    rules: tuple[tuple[str, str], ...]
    input_universe: tuple[float, float]
    output_universe: tuple[float, float]
    resolution: int = 401

    def __post_init__(self) -> None:
        n_in = {s.name for s in self.inputs}
        n_out = {s.name for s in self.outputs}
        for a, b in self.rules:
            if a not in n_in or b not in n_out:
                raise ValueError(f"{self.name}: rule '{a} -> {b}' names an unknown set "
                                 f"(inputs {sorted(n_in)}, outputs {sorted(n_out)})")
        for lo, hi, what in (*self.input_universe, "input"), (*self.output_universe, "output"):
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ValueError(f"{self.name}: {what} universe must be finite with lo < hi, got [{lo}, {hi}]")
        if self.resolution < 11:
            raise ValueError(f"{self.name}: resolution must be >= 11, got {self.resolution}")

    def grid(self) -> np.ndarray:
        return np.linspace(*self.output_universe, self.resolution)

    def rule_tables(self) -> tuple[list[FuzzySet], np.ndarray]:
        """(antecedent set per rule, consequent membership per rule on the output grid)."""
        by_in = {s.name: s for s in self.inputs}
        by_out = {s.name: s for s in self.outputs}
        y = self.grid()
        return [by_in[a] for a, _ in self.rules], np.array([by_out[b](y) for _, b in self.rules])

    def __call__(self, e) -> np.ndarray:
        """Crisp output for an array of errors (clamped to the input universe)."""
        e = np.clip(np.asarray(e, dtype=float), *self.input_universe)
        ante, cons = self.rule_tables()
        w = np.stack([a(e) for a in ante], axis=-1)  # (..., rules)
        agg = np.max(np.minimum(w[..., None], cons), axis=-2)  # (..., grid)
        y = self.grid()
        den = agg.sum(axis=-1)
        return np.where(den > 0, (agg @ y) / np.where(den > 0, den, 1.0), 0.0)


def _parse_set(name: str, spec) -> FuzzySet:
    if not (isinstance(spec, (list, tuple)) and spec and isinstance(spec[0], str)):
        raise ValueError(f"fuzzy set {name}: expected [tri|trap, breakpoints...], got {spec!r}")
    return FuzzySet(name, spec[0], tuple(float(v) for v in spec[1:]))


def load_design(path: str | Path | None = None) -> dict[str, MamdaniFLC]:
    """The four FLCs from a design YAML (default: the shipped ``designs/fuzzy.yaml``)."""
    if path in (None, ""):
        text = importlib.resources.files("mwcv_heading_ctrl").joinpath("designs", "fuzzy.yaml").read_text()
        src = "designs/fuzzy.yaml"
    else:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"fuzzy design file not found: {p}")
        text, src = p.read_text(), str(p)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{src}: not valid YAML: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("controllers"), dict):
        raise ValueError(f"{src}: needs a 'controllers' mapping with r1 r2 l1 l2")
    missing = set(WHEELS) - set(data["controllers"])
    if missing:
        raise ValueError(f"{src}: missing controllers {sorted(missing)}")
    res = int(data.get("resolution", 401))
    out = {}
    for w in WHEELS:
        c = data["controllers"][w]
        try:
            out[w] = MamdaniFLC(
                name=f"{src}:{w}",
                inputs=tuple(_parse_set(k, v) for k, v in c["input"]["sets"].items()),
                outputs=tuple(_parse_set(k, v) for k, v in c["output"]["sets"].items()),
                rules=tuple((str(a), str(b)) for a, b in c["rules"].items()),
                input_universe=tuple(float(v) for v in c["input"]["universe"]),
                output_universe=tuple(float(v) for v in c["output"]["universe"]),
                resolution=res)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{src}: controller {w}: missing or malformed key {exc}") from None
    return out


class FuzzyMaps:
    """The four FLCs evaluated together (vectorised): ``f(e) -> (..., 4)`` commands."""

    def __init__(self, flcs: dict[str, MamdaniFLC]) -> None:
        self.flcs = [flcs[w] for w in WHEELS]
        r = max(len(f.rules) for f in self.flcs)
        n = max(f.resolution for f in self.flcs)
        # pad to a common (4, rules, grid): padded rules never fire (their antecedent is an
        # empty set far outside the universe), padded grid points have zero consequent grade
        self._cons = np.zeros((4, r, n))
        self._y = np.zeros((4, n))
        # antecedents as trapezoids (a, b, c, d); a triangle is a trapezoid with b == c
        self._abcd = np.tile(np.array([np.inf, np.inf, np.inf, np.inf]), (4, r, 1))
        for i, f in enumerate(self.flcs):
            ante, cons = f.rule_tables()
            self._cons[i, :cons.shape[0], :cons.shape[1]] = cons
            self._y[i, :f.resolution] = f.grid()
            for j, a in enumerate(ante):
                p = a.params
                self._abcd[i, j] = (p[0], p[1], p[1], p[2]) if a.kind == "tri" else p
        self._lo = np.array([f.input_universe[0] for f in self.flcs])
        self._hi = np.array([f.input_universe[1] for f in self.flcs])
        a, b, c, d = np.moveaxis(self._abcd, -1, 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            self._inv_rise = np.where(b > a, 1.0 / (b - a), 0.0)
            self._inv_fall = np.where(d > c, 1.0 / (d - c), 0.0)

    def grades(self, e: np.ndarray) -> np.ndarray:
        """Firing strength of every rule: (m, 4, rules) for m errors (clamped per FLC)."""
        ec = np.clip(np.asarray(e, float).reshape(-1)[:, None], self._lo, self._hi)[:, :, None]  # (m, 4, 1)
        a, b, c, d = np.moveaxis(self._abcd, -1, 0)
        with np.errstate(invalid="ignore"):  # padded rules have infinite breakpoints
            rise = np.where((ec >= b) | (b <= a), 1.0, (ec - a) * self._inv_rise)
            fall = np.where((ec <= c) | (d <= c), 1.0, (d - ec) * self._inv_fall)
        w = np.clip(np.minimum(rise, fall), 0.0, 1.0)
        return np.where(np.isfinite(a), w, 0.0)

    def __call__(self, e, chunk: int = 256) -> np.ndarray:
        e = np.asarray(e, dtype=float)
        flat = e.reshape(-1)
        out = np.empty((flat.size, 4))
        for k in range(0, flat.size, chunk):
            w = self.grades(flat[k:k + chunk])
            agg = np.max(np.minimum(w[..., None], self._cons[None]), axis=2)  # (m, 4, grid)
            den = agg.sum(axis=-1)
            num = np.einsum("mig,ig->mi", agg, self._y)
            out[k:k + chunk] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        return out.reshape(*e.shape, 4)

    def slopes(self) -> np.ndarray:
        """d f_i / d e at e = 0 (central difference, step 1e-4 of the narrowest input set)."""
        widths = [np.diff(s.params).max() for f in self.flcs for s in f.inputs if np.diff(s.params).max() > 0]
        h = 1e-4 * min(widths)
        f = self(np.array([-h, h]))
        return (f[1] - f[0]) / (2 * h)


class FuzzyBank:
    """Controller interface (like :class:`~mwcv_heading_ctrl.core.pid.PidBank`) for the FLCs.

    Static: u = clip(f(ref - meas), limit); no state, so a restart is bumpless only in the
    sense that nothing winds up.
    """

    def __init__(self, maps: FuzzyMaps, dt_s: float, limit: float = np.inf) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        if not limit > 0.0:
            raise ValueError(f"limit must be > 0 (inf for none), got {limit}")
        self.maps = maps
        self.dt_s = float(dt_s)
        self.limit = float(limit)
        self.reset()

    def reset(self) -> None:
        self.u = np.zeros(4)
        self.saturated = False

    def reset_bumpless(self, u_applied, ref_deg: float, meas_deg: float) -> None:
        self.u = np.asarray(u_applied, float).reshape(4).copy()

    def step(self, ref_deg: float, meas_deg: float) -> np.ndarray:
        v = self.maps(np.array([ref_deg - meas_deg]))[0]
        u = np.clip(v, -self.limit, self.limit)
        self.saturated = bool(np.any(u != v))
        self.u = u
        return u.copy()

    def linear_ss(self):
        """Local linearisation at e = 0: a static gain per wheel (no states)."""
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((4, 0)), self.maps.slopes().reshape(4, 1)
