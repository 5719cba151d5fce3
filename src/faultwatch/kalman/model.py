"""The data of a fitted Kalman detector: per-output models, stream state, results.

- :class:`KalmanState`: what a stream carries between chunks (JSON-able);
- :class:`OutputModel`: one output's identified model (Hammerstein or
  physics-shaped) and its filter settings;
- :class:`FilterResult` and :class:`Decision`: what the filter step and the
  alarm step of :meth:`faultwatch.kalman.KalmanMonitor.evaluate` return;
- the layout of an output's auxiliary state (``AUX_*``) and the FIR length.

May import: NumPy, :mod:`faultwatch.alarms`, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..alarms import HysteresisState
from ..exceptions import DataError

__all__ = [
    "AUX_COUNT",
    "AUX_DOUBT",
    "AUX_LOCK",
    "AUX_QUIET",
    "AUX_SMOOTH",
    "FIR_CHOICES",
    "FIR_MAX",
    "Decision",
    "FilterResult",
    "KalmanState",
    "OutputModel",
    "aux_field",
    "finite_or_none",
]

#: Longest FIR of the commands (samples): fast, decaying dynamics such as a
#: lightly damped shaft mode, without filter states.
FIR_MAX = 32
#: FIR lengths the cross-validation tries.
FIR_CHOICES: tuple[int, ...] = (1, 8, 32)


@dataclass
class KalmanState:
    """What a stream carries between chunks (JSON-able through :meth:`to_dict`).

    Attributes
    ----------
    x : list of list of float
        Predicted model states of each output (one per pole).
    P : list of list of list of float
        Their covariance.
    phi_last : list of float
        Input basis of the previous command (the model's one-sample delay).
    z : list of float
        MEWMA state.
    alarm : HysteresisState
    n_seen : int
    """

    x: list[list[float]]
    P: list[list[list[float]]]
    phi_last: list[float]
    z: list[float]
    alarm: HysteresisState = field(default_factory=HysteresisState)
    n_seen: int = 0
    aux: list[list[float]] = field(default_factory=list)
    loop: list[float] = field(default_factory=list)
    z_hist: list[list[float]] = field(default_factory=list)
    last: list[float] = field(default_factory=list)
    cusum: list[list[float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "x": [list(map(float, v)) for v in self.x],
            "P": [[list(map(float, row)) for row in m] for m in self.P],
            "phi_last": list(map(float, self.phi_last)),
            "z": list(map(float, self.z)),
            "alarm": self.alarm.to_dict(),
            "n_seen": int(self.n_seen),
            "aux": [list(map(float, a)) for a in self.aux],
            "loop": list(map(float, self.loop)),
            "z_hist": [list(map(float, r)) for r in self.z_hist],
            "last": [None if math.isnan(v) else float(v) for v in self.last],
            "cusum": [list(map(float, row)) for row in self.cusum],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> KalmanState:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                x=[list(map(float, v)) for v in data["x"]],
                P=[[list(map(float, row)) for row in m] for m in data["P"]],
                phi_last=list(map(float, data["phi_last"])),
                z=list(map(float, data["z"])),
                alarm=HysteresisState.from_dict(data["alarm"]),
                n_seen=int(data["n_seen"]),
                aux=[list(map(float, a)) for a in data["aux"]],
                loop=list(map(float, data["loop"])),
                z_hist=[list(map(float, r)) for r in data["z_hist"]],
                last=[
                    math.nan if v is None else float(v) for v in data.get("last", [])
                ],
                cusum=[list(map(float, row)) for row in data.get("cusum", [])],
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"Corrupt KalmanMonitor state: {exc!r}.") from None

    def copy(self) -> KalmanState:
        return KalmanState.from_dict(self.to_dict())


@dataclass
class OutputModel:
    taus: np.ndarray  # (nf,) time constants [samples]
    basis: np.ndarray  # (M,) bool: which basis columns the model uses
    b: np.ndarray  # (nf, M) input weights of each pole (zeros where unused)
    d: np.ndarray  # (M,) weights of phi(u(k-1))
    c: float
    noise: float  # measurement noise std (R = noise**2)
    q: np.ndarray  # (nf,) process-noise variances (physics: (1,))
    p0: float  # initial state variance
    kind: str = "hammerstein"  # or "physics"
    driver: int = -1  # physics: the output whose prediction drives this one
    theta: np.ndarray = field(default_factory=lambda: np.zeros(3))  # physics (a, b, c)
    floor: float = 0.0  # physics: smallest state for the linearisation
    rho_tau: float = 1.0  # physics: low-pass time constant of the equilibrium check
    rho_scale: float = np.inf  # physics: normal spread of the equilibrium residual
    eq: np.ndarray = field(default_factory=lambda: np.zeros(0))  # sqrt(y) = eq0 q + eq1
    fir: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 0))
    )  # (lags 2.., inputs)

    @property
    def poles(self) -> np.ndarray:
        return np.exp(-1.0 / self.taus)

    def to_dict(self) -> dict[str, Any]:
        return {
            "taus": self.taus.tolist(),
            "basis": self.basis.astype(int).tolist(),
            "b": self.b.tolist(),
            "d": self.d.tolist(),
            "c": float(self.c),
            "noise": float(self.noise),
            "q": self.q.tolist(),
            "p0": float(self.p0),
            "kind": self.kind,
            "driver": int(self.driver),
            "theta": self.theta.tolist(),
            "floor": float(self.floor),
            "rho_tau": float(self.rho_tau),
            "eq": self.eq.tolist(),
            "fir": self.fir.tolist(),
            "fir_inputs": int(self.fir.shape[1]),
            "rho_scale": float(self.rho_scale) if np.isfinite(self.rho_scale) else None,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OutputModel:
        nf = len(data["taus"])
        m = len(data["d"])
        return cls(
            taus=np.asarray(data["taus"], dtype=np.float64).reshape(nf),
            basis=np.asarray(data["basis"], dtype=bool).reshape(m),
            b=np.asarray(data["b"], dtype=np.float64).reshape(nf, m),
            d=np.asarray(data["d"], dtype=np.float64).reshape(m),
            c=float(data["c"]),
            noise=float(data["noise"]),
            q=np.asarray(data["q"], dtype=np.float64).reshape(-1),
            p0=float(data["p0"]),
            kind=str(data["kind"]),
            driver=int(data["driver"]),
            theta=np.asarray(data["theta"], dtype=np.float64).reshape(3),
            floor=float(data["floor"]),
            rho_tau=float(data["rho_tau"]),
            eq=np.asarray(data["eq"], dtype=np.float64).reshape(-1),
            fir=(
                np.asarray(data["fir"], dtype=np.float64).reshape(
                    -1, int(data["fir_inputs"])
                )
                if int(data["fir_inputs"])
                else np.zeros((0, 0))
            ),
            rho_scale=(
                np.inf if data["rho_scale"] is None else float(data["rho_scale"])
            ),
        )


#: The auxiliary state of a physics output (``KalmanState.aux[j]``): the two
#: low-passes of the equilibrium check, the re-anchoring run, the second driver
#: hypothesis (x, P, run, the two mean squared innovations, split flag) and the
#: samples since the driver's channel was last locked out, then each
#: hypothesis' lockout (run, low-passed innovation, reference; ``step_hold``).
#: Shorter lists come from states saved before the later fields (their
#: defaults apply). An identified output's is one number, ``AUX_SMOOTH``: the EWMA
#: of its whitened innovations (``smooth_protect``; empty in older states: 0).
AUX_COUNT, AUX_QUIET = 2, 9
AUX_DOUBT = slice(3, 9)
AUX_LOCK = slice(10, 16)
AUX_SMOOTH = 0


def finite_or_none(value: float) -> float | None:
    """JSON has no infinity: an unset level is stored as null."""
    return float(value) if math.isfinite(value) else None


def aux_field(values: list[float], index: int, default: float) -> float:
    """One field of an output's auxiliary state, or its default."""
    return float(values[index]) if len(values) > index else float(default)


class FilterResult(NamedTuple):
    """What the Kalman filters give for a chunk (:meth:`KalmanMonitor._filter`)."""

    #: (n, outputs) whitened innovations
    eps: np.ndarray
    #: (n, outputs) innovations
    innov: np.ndarray
    #: the next state's ``x``, ``P``, ``phi_last``, ``aux``, ``loop``, ``z_hist``
    x: list[Any]
    P: list[Any]
    phi_last: list[float]
    aux: list[list[float]]
    loop: list[float]
    z_hist: list[list[float]]


class Decision(NamedTuple):
    """From whitened innovations to the alarm (:meth:`KalmanMonitor._decide`)."""

    #: (n,) MEWMA statistic, NaN on rows not scored
    t2: np.ndarray
    #: (n, outputs) MEWMA vectors
    z: np.ndarray
    #: the MEWMA vector after the last row (the next state's ``z``)
    z_last: np.ndarray
    #: (n,) largest CUSUM sum (NaN on rows not scored), None without the hold
    cusum: np.ndarray | None
    #: (2, outputs) CUSUM sums after the last row, None without the hold
    cusum_last: np.ndarray | None
    #: (n,) rows that may start an alarm
    exceed: np.ndarray
    #: (n,) the alarm
    alarm: np.ndarray
    #: the alarm logic's state after the last row
    alarm_state: HysteresisState
