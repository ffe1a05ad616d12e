"""What the FDD side of a scenario says: the detector structure, the requirements, and
the tuning and worst-case options."""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from .base import (
    Float,
    Identifier,
    Int,
    LocatedError,
    _check_range,
    _Frozen,
)

# --------------------------------------------------------------------------- FDD structure


class FirstOrderResidual(_Frozen):
    """Paper eq. 26 for the actuator model ``y = k0/(s + k0) (u + f)``.

    Parameters
    ----------
    a_1ps : float
        Residual filter pole a [1/s] (R_f = a/(s + a)).
    k0_1ps : float
        Linear actuator gain k0 [1/s] (15.7: time constant 63 ms).
    """

    kind: Literal["actuator_first_order"] = "actuator_first_order"
    a_1ps: Float = Field(10.0, gt=0.0, le=1000.0, description="filter pole a [1/s]")
    k0_1ps: Float = Field(15.7, gt=0.0, le=1000.0, description="actuator gain k0 [1/s]")


class TransferFunctionResidual(_Frozen):
    """A general residual ``r = Y(s) y + U(s) u`` from continuous transfer functions.

    Coefficients are in descending powers of s; each must be proper.

    Parameters
    ----------
    y_num, y_den, u_num, u_den : tuple of float
        Numerator and denominator of the y and u channels.
    method : str
        Discretisation method (scipy ``cont2discrete``).
    """

    kind: Literal["transfer_function"] = "transfer_function"
    y_num: tuple[Float, ...] = Field(min_length=1, description="y-channel numerator")
    y_den: tuple[Float, ...] = Field(min_length=1, description="y-channel denominator")
    u_num: tuple[Float, ...] = Field(min_length=1, description="u-channel numerator")
    u_den: tuple[Float, ...] = Field(min_length=1, description="u-channel denominator")
    method: Literal["zoh", "foh", "bilinear", "impulse"] = "zoh"

    @model_validator(mode="after")
    def _proper(self) -> TransferFunctionResidual:
        for ch in ("y", "u"):
            num, den = getattr(self, f"{ch}_num"), getattr(self, f"{ch}_den")
            if den[0] == 0:
                raise LocatedError((f"{ch}_den",), "leading coefficient must not be zero")
            if len(_strip(num)) > len(den):
                raise LocatedError((f"{ch}_num",), "transfer function must be proper")
        return self


def _strip(coeffs: tuple[float, ...]) -> tuple[float, ...]:
    i = 0
    while i < len(coeffs) - 1 and coeffs[i] == 0:
        i += 1
    return coeffs[i:]


Residual = Annotated[
    Union[FirstOrderResidual, TransferFunctionResidual],  # noqa: UP007
    Field(discriminator="kind"),
]


class NarendraParams(_Frozen):
    """Narendra evaluation filter, paper eq. 8.

    ``theta(t) = alpha |r(t)| + beta int_0^t exp(-gamma (t - tau)) |r(tau)| dtau``

    Parameters
    ----------
    alpha : float
        Instantaneous weight [-], >= 0.
    beta : float
        Weight of the fading-memory integral [1/s], >= 0.
    gamma_1ps : float
        Forgetting factor gamma [1/s], >= 0.
    """

    alpha: Float = Field(ge=0.0, description="instantaneous weight [-]")
    beta: Float = Field(ge=0.0, description="integral weight [1/s]")
    gamma_1ps: Float = Field(ge=0.0, description="forgetting factor [1/s]")

    @model_validator(mode="after")
    def _not_zero(self) -> NarendraParams:
        if self.alpha == 0 and self.beta == 0:
            raise LocatedError(("alpha",), "alpha and beta are both zero: theta would be 0")
        return self


class FDDConfig(_Frozen):
    """The FDD structure and its parameters eta.

    Parameters
    ----------
    residual : FirstOrderResidual or TransferFunctionResidual
        Residual generator (``kind`` selects).
    evaluation : NarendraParams
        Residual evaluation filter.
    threshold : float or None
        Fixed threshold J_th [deg]; None derives ``(1 + eps) J_f`` from the
        fault-free runs.
    """

    residual: Residual
    evaluation: NarendraParams
    threshold: Float | None = Field(None, gt=0.0, description="fixed J_th; null: (1+eps) J_f")


class Requirements(_Frozen):
    """Certification requirements.

    Parameters
    ----------
    t_d_s : float
        Detectability window t_d after fault onset [s] (J_d, eq. 11).
    eps : float
        Threshold margin in [0, 1): ``(1+eps) J_f <= J_th <= (1-eps) J_d``.
    detection_time_s : float
        Required worst-case detection time C_DT [s].
    max_false_alarm_per_hour : float or None
        Gate of the ``montecarlo`` stage: the one-sided upper confidence bound of the
        false-alarm rate per flight hour must not exceed it [1/h].
    max_missed_probability : float or None
        Gate of the ``montecarlo`` stage: the one-sided upper confidence bound of the
        probability that a fault is not detected within ``t_d_s`` must not exceed it.
    """

    t_d_s: Float = Field(gt=0.0, le=600.0, description="detectability window [s]")
    eps: Float = Field(0.05, ge=0.0, lt=1.0, description="threshold margin [-]")
    detection_time_s: Float = Field(gt=0.0, le=600.0, description="required C_DT [s]")
    max_false_alarm_per_hour: Float | None = Field(
        None,
        gt=0.0,
        description="Monte Carlo: upper confidence bound of false alarms per flight hour [1/h]",
    )
    max_missed_probability: Float | None = Field(
        None,
        gt=0.0,
        lt=1.0,
        description="Monte Carlo: upper confidence bound of P(no detection within t_d) [-]",
    )


# --------------------------------------------------------------------------- tuning / worst case

TUNABLE_PARAMETERS: tuple[str, ...] = ("alpha", "beta", "gamma", "a")

_ParamRange = tuple[Annotated[Float, Field(ge=0.0)], Annotated[Float, Field(ge=0.0)]]


class TuningOptions(_Frozen):
    """Tuning problems (17)-(20), solved by differential evolution.

    Parameters
    ----------
    parameters : mapping
        ``{name: (lo, hi)}`` searched or ``{name: value}`` fixed, for names in
        alpha, beta, gamma (gamma_1ps) and a (a_1ps); names left out keep their
        ``fdd`` value.
    problems : tuple of str
        Which problems to solve: ``min_crb`` (17), ``min_cdt`` (18), ``min_clf``
        (19), ``weighted`` (20).
    weights : tuple of float
        ``(nu1, nu2)`` of the weighted problem ``nu1 C_DT + nu2 C_LF``.
    popsize, maxiter, tol, polish, workers
        scipy ``differential_evolution`` options (workers -1: all cores).
    clf_fault : str or None
        Id of the amplitude fault class whose amplitude C_LF bisects.
    clf_bracket : tuple of float or None
        ``(lo, hi)`` amplitude magnitudes bracketing C_LF, in the fault's unit.
    clf_rel_tol : float
        Relative tolerance of the bisection.
    """

    parameters: dict[
        Literal["alpha", "beta", "gamma", "a"], _ParamRange | Annotated[Float, Field(ge=0.0)]
    ] = Field(min_length=1, description="{name: [lo, hi]} searched or {name: value} fixed")
    problems: tuple[Literal["min_crb", "min_cdt", "min_clf", "weighted"], ...] = Field(
        ("min_crb",), min_length=1, description="problems (17)-(20) to solve"
    )
    weights: tuple[Annotated[Float, Field(ge=0.0)], Annotated[Float, Field(ge=0.0)]] = Field(
        (1.0, 1.0), description="(nu1, nu2) of the weighted problem"
    )
    popsize: Int = Field(15, ge=1, le=1000)
    maxiter: Int = Field(100, ge=1, le=100000)
    tol: Float = Field(1e-6, gt=0.0, lt=1.0)
    polish: bool = True
    workers: Int = Field(1, ge=-1, description="parallel evaluations; -1: all cores")
    clf_fault: Identifier | None = Field(None, description="fault id whose amplitude C_LF bisects")
    clf_bracket: tuple[Annotated[Float, Field(gt=0.0)], Annotated[Float, Field(gt=0.0)]] | None = (
        Field(None, description="(lo, hi) amplitude magnitude bracket")
    )
    clf_rel_tol: Float = Field(0.02, gt=0.0, lt=1.0, description="bisection relative tolerance")

    @field_validator("parameters")
    @classmethod
    def _ranges(cls, value: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in TUNABLE_PARAMETERS:
            if name not in value:
                continue
            v = value[name]
            if isinstance(v, tuple):
                _check_range(v)
            if name == "a" and min(v if isinstance(v, tuple) else (v,)) <= 0:
                raise ValueError("a must be positive")
            out[name] = v
        if not any(isinstance(v, tuple) and v[0] < v[1] for v in out.values()):
            raise ValueError("no free parameter: give at least one (lo, hi) range with lo < hi")
        return out

    @field_validator("problems")
    @classmethod
    def _unique_problems(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(value)) != len(value):
            raise ValueError("duplicate problem")
        return value

    @field_validator("workers")
    @classmethod
    def _workers(cls, value: int) -> int:
        if value == 0:
            raise ValueError("workers must be >= 1, or -1 for all cores")
        return value

    @model_validator(mode="after")
    def _clf(self) -> TuningOptions:
        if self.weights == (0.0, 0.0):
            raise LocatedError(("weights",), "weights must not both be zero")
        if self.clf_bracket is not None and self.clf_bracket[0] >= self.clf_bracket[1]:
            raise LocatedError(("clf_bracket",), "lower end must be below the upper end")
        needs = [p for p in self.problems if p in ("min_clf", "weighted")]
        if needs and self.clf_fault is None:
            raise LocatedError(("clf_fault",), f"required by problem {needs[0]!r}")
        if self.clf_fault is not None and self.clf_bracket is None:
            raise LocatedError(("clf_bracket",), "required when clf_fault is set")
        return self


class WorstCaseOptions(_Frozen):
    """Global worst-case search over the continuous envelope (new simulations).

    Parameters
    ----------
    maxiter : int
        Differential evolution generations.
    popsize : int
        Population size multiplier.
    refine : bool
        Refine the best point with a local search.
    """

    maxiter: Int = Field(20, ge=1, le=10000)
    popsize: Int = Field(8, ge=1, le=1000)
    refine: bool = True
