"""The fault set F: elevator actuator faults as small runtime objects.

Built from plain values (the scenario layer's models are not imported)::

    make_fault(kind, onset_s, amplitude=None, frequency_hz=None)

=========================  =================================  ===========================
kind                       amplitude                          effect from onset t_f
=========================  =================================  ===========================
``none``                   --                                 nothing (:data:`NO_FAULT`)
``jam``                    -- (must be None)                  rod frozen at x(t_f)
``bias``                   offset, deg                        u' = u + a
``runaway``                ramp rate, deg/s (signed)          u' = u + a (t - t_f)
``oscillation``            amplitude, deg; needs frequency    u' = u + a sin(2 pi f (t - t_f))
``loss_of_effectiveness``  lost fraction in [0, 1]            u' = x_f + (1 - a)(u - x_f)
=========================  =================================  ===========================

``x_f`` is the rod position at the first faulty row. Every fault acts on the command the
actuator receives (``u'`` replaces the control law's ``u``; the logged ``u`` stays the
control law's). The jam returns ``x_f`` as the command: with the exact ZOH integration
of the actuator, ``x_{n+1} = u' + (x_n - u') p = x_f`` exactly, whatever the load, gain or
limits, so the rod is frozen bit for bit while the control law's command departs. The
loss of effectiveness keeps the rod's static gain to command changes after the onset at
``1 - a`` around the onset position (``a = 1`` is a jam, ``a = 0`` no fault); its
dynamics are unchanged.

Contract with the actuator (the cheap design: the actuator holds the fault)::

    fault.onset_s                 float; inf for no fault
    fault.reset()                 forget state captured at onset (called by actuator.reset)
    fault.apply(t, u, x) -> u'    only called for rows with t >= onset_s - 1e-9

:class:`fddflight.plant.actuator.HydraulicActuator` checks ``t_n >= onset`` itself (one
float comparison per step, the whole cost of a fault-free run) and calls ``apply`` only
once the fault is active. Outside the actuator, ``fault.command(t, u, x)`` does the
onset check too: ``x = act.step(fault.command(t, u, act.x), load, dt)`` with a
fault-free actuator is equivalent.

A fault object holds state (``x_f``): one object per running actuator, reset per run.
"""

from __future__ import annotations

import math

# the onset rule is the scenario's timing convention, shared with the FDD side
from fddflight.scenario.timing import NEVER_ROW as NEVER_ROW
from fddflight.scenario.timing import ONSET_TOL_S as ONSET_TOL_S
from fddflight.scenario.timing import onset_row as onset_row

_sin = math.sin

#: fault kinds accepted by :func:`make_fault`
FAULT_KINDS = ("none", "jam", "bias", "runaway", "oscillation", "loss_of_effectiveness")


class Fault:
    """Base class; subclasses override :meth:`apply`."""

    __slots__ = ("onset_s", "amplitude", "frequency_hz", "_x0")
    kind = "none"

    def __init__(
        self, onset_s: float, amplitude: float | None = None, frequency_hz: float | None = None
    ) -> None:
        self.onset_s = float(onset_s)
        self.amplitude = amplitude
        self.frequency_hz = frequency_hz
        self._x0: float | None = None

    def reset(self) -> None:
        self._x0 = None

    def is_active(self, t: float) -> bool:
        return t >= self.onset_s - ONSET_TOL_S

    def apply(self, t: float, u: float, x: float) -> float:  # pragma: no cover - overridden
        return u

    def command(self, t: float, u: float, x: float) -> float:
        """The command the actuator sees at time ``t`` (rod at ``x``)."""
        if t >= self.onset_s - ONSET_TOL_S:
            return self.apply(t, u, x)
        return u

    @property
    def x_onset(self) -> float | None:
        """Rod position captured at the first faulty row (jam, loss of effectiveness)."""
        return self._x0

    def spec(self) -> dict[str, float | str | None]:
        return {
            "kind": self.kind,
            "onset_s": self.onset_s,
            "amplitude": self.amplitude,
            "frequency_hz": self.frequency_hz,
        }

    def __repr__(self) -> str:
        extra = "" if self.amplitude is None else f", amplitude={self.amplitude!r}"
        if self.frequency_hz is not None:
            extra += f", frequency_hz={self.frequency_hz!r}"
        return f"{type(self).__name__}(onset_s={self.onset_s!r}{extra})"


class NoFault(Fault):
    __slots__ = ()
    kind = "none"

    def __init__(self) -> None:
        super().__init__(math.inf)

    def apply(self, t: float, u: float, x: float) -> float:
        return u

    def command(self, t: float, u: float, x: float) -> float:
        return u


class Jam(Fault):
    __slots__ = ()
    kind = "jam"

    def apply(self, t: float, u: float, x: float) -> float:
        x0 = self._x0
        if x0 is None:
            self._x0 = x0 = x
        return x0


class Bias(Fault):
    __slots__ = ()
    kind = "bias"

    def apply(self, t: float, u: float, x: float) -> float:
        return u + self.amplitude


class Runaway(Fault):
    __slots__ = ()
    kind = "runaway"

    def apply(self, t: float, u: float, x: float) -> float:
        return u + self.amplitude * (t - self.onset_s)


class Oscillation(Fault):
    __slots__ = ("_w",)
    kind = "oscillation"

    def __init__(self, onset_s: float, amplitude: float, frequency_hz: float) -> None:
        super().__init__(onset_s, amplitude, frequency_hz)
        self._w = 2.0 * math.pi * frequency_hz

    def apply(self, t: float, u: float, x: float) -> float:
        return u + self.amplitude * _sin(self._w * (t - self.onset_s))


class LossOfEffectiveness(Fault):
    __slots__ = ("_keep",)
    kind = "loss_of_effectiveness"

    def __init__(self, onset_s: float, amplitude: float) -> None:
        super().__init__(onset_s, amplitude)
        self._keep = 1.0 - amplitude

    def apply(self, t: float, u: float, x: float) -> float:
        x0 = self._x0
        if x0 is None:
            self._x0 = x0 = x
        return x0 + self._keep * (u - x0)


#: the shared fault-free object (stateless)
NO_FAULT = NoFault()

_CLASSES: dict[str, type[Fault]] = {
    "jam": Jam,
    "bias": Bias,
    "runaway": Runaway,
    "oscillation": Oscillation,
    "loss_of_effectiveness": LossOfEffectiveness,
}


def _finite(name: str, kind: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"fault {kind}: {name} must be a finite number, got {value!r}")
    return float(value)


def make_fault(
    kind: str,
    onset_s: float = math.inf,
    amplitude: float | None = None,
    frequency_hz: float | None = None,
) -> Fault:
    """Build a fault object; a ``ValueError`` names the kind and the bad value.

    ``kind == "none"`` returns :data:`NO_FAULT` (onset, amplitude, frequency ignored).
    ``amplitude`` is required for all kinds but ``jam`` (where it must be None);
    ``frequency_hz`` (> 0) only for ``oscillation``. See the module table for units.
    """
    if kind == "none":
        return NO_FAULT
    cls = _CLASSES.get(kind)
    if cls is None:
        raise ValueError(f"unknown fault kind {kind!r} (known: {', '.join(FAULT_KINDS)})")
    onset = _finite("onset_s", kind, onset_s)
    if onset < 0.0:
        raise ValueError(f"fault {kind}: onset_s must be >= 0, got {onset_s!r}")
    if kind != "oscillation" and frequency_hz is not None:
        raise ValueError(f"fault {kind}: frequency_hz applies to oscillation only")
    if kind == "jam":
        if amplitude is not None:
            raise ValueError("fault jam: takes no amplitude (the rod freezes where it is)")
        return Jam(onset)
    if amplitude is None:
        raise ValueError(f"fault {kind}: amplitude is required")
    a = _finite("amplitude", kind, amplitude)
    if kind == "oscillation":
        if frequency_hz is None:
            raise ValueError("fault oscillation: frequency_hz is required")
        f = _finite("frequency_hz", kind, frequency_hz)
        if f <= 0.0:
            raise ValueError(f"fault oscillation: frequency_hz must be > 0, got {frequency_hz!r}")
        return Oscillation(onset, a, f)
    if kind == "loss_of_effectiveness":
        if not 0.0 <= a <= 1.0:
            raise ValueError(
                f"fault loss_of_effectiveness: amplitude is the lost fraction "
                f"in [0, 1], got {amplitude!r}"
            )
        return LossOfEffectiveness(onset, a)
    return cls(onset, a)
