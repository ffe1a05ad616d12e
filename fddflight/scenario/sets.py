"""The finite sets of a scenario: maneuvers U, disturbances D and faults F."""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Literal, Union

from pydantic import (
    Field,
)

from .base import (
    Float,
    Identifier,
    Int,
    NonZeroFloat,
    _Frozen,
)

# --------------------------------------------------------------------------- maneuvers (U)


_StartS = Annotated[Float, Field(ge=0.0, description="start time [s]")]


class _Maneuver(_Frozen):
    id: Identifier = Field(description="unique maneuver id")


class Level(_Maneuver):
    """Trimmed level flight with the autopilot holding altitude, heading and speed."""

    kind: Literal["level"] = "level"
    start_s: _StartS = 0.0


class Turn(_Maneuver):
    """Coordinated autopilot turn.

    Parameters
    ----------
    bank_deg : float
        Bank angle magnitude (0, 45] [deg].
    direction : {"left", "right"}
        Turn direction.
    start_s : float
        Roll-in start [s].
    duration_s : float or None
        Time from ``start_s`` to the roll-out [s]; ``None`` holds the bank to the end.
    roll_rate_dps : float
        Roll-in and roll-out rate [deg/s].
    """

    kind: Literal["turn"] = "turn"
    bank_deg: Float = Field(gt=0.0, le=45.0, description="bank angle magnitude [deg]")
    direction: Literal["left", "right"] = Field(description="turn direction")
    start_s: _StartS
    duration_s: Float | None = Field(
        None, gt=0.0, description="time to roll-out [s]; null holds the bank to the end"
    )
    roll_rate_dps: Float = Field(5.0, gt=0.0, le=30.0, description="roll rate [deg/s]")

    @property
    def signed_bank_deg(self) -> float:
        """Bank angle with sign, positive right wing down."""
        return self.bank_deg if self.direction == "right" else -self.bank_deg


class _Doublet(_Maneuver):
    """A piloted doublet superimposed on the autopilot output: +a, then -a.

    Parameters
    ----------
    half_period_s : float
        Duration of each half of the doublet [s].
    start_s : float
        Start time [s].
    rise_s : float
        Time each edge takes (a pilot's input has a finite rate; 0 gives steps).
    """

    half_period_s: Float = Field(gt=0.0, le=30.0, description="half period [s]")
    start_s: _StartS
    rise_s: Float = Field(0.3, ge=0.0, le=5.0, description="duration of each edge [s]")


class PitchDoublet(_Doublet):
    """Piloted elevator doublet (see :class:`_Doublet` for the timing fields).

    Parameters
    ----------
    amplitude_deg : float
        Elevator amplitude [deg], nonzero, first half positive (trailing edge down)
        when positive.
    """

    kind: Literal["pitch_doublet"] = "pitch_doublet"
    amplitude_deg: NonZeroFloat = Field(ge=-10.0, le=10.0, description="elevator amplitude [deg]")


class RollDoublet(_Doublet):
    """Piloted aileron doublet (see :class:`_Doublet` for the timing fields).

    Parameters
    ----------
    amplitude_deg : float
        Aileron amplitude [deg], nonzero.
    """

    kind: Literal["roll_doublet"] = "roll_doublet"
    amplitude_deg: NonZeroFloat = Field(ge=-20.0, le=20.0, description="aileron amplitude [deg]")


class AltitudeChange(_Maneuver):
    """Autopilot climb or descent to a new altitude.

    Parameters
    ----------
    delta_ft : float
        Altitude change [ft], nonzero (positive climbs).
    vertical_speed_fpm : float
        Target vertical speed magnitude [ft/min].
    start_s : float
        Start time [s].
    """

    kind: Literal["altitude_change"] = "altitude_change"
    delta_ft: NonZeroFloat = Field(ge=-10000.0, le=10000.0, description="altitude change [ft]")
    vertical_speed_fpm: Float = Field(1500.0, gt=0.0, le=6000.0, description="[ft/min]")
    start_s: _StartS


class HeadingChange(_Maneuver):
    """Autopilot heading change (a turn that ends on a new heading).

    Parameters
    ----------
    delta_deg : float
        Heading change [deg] in [-180, 180], nonzero (positive turns right).
    max_bank_deg : float
        Bank angle limit (0, 45] [deg].
    start_s : float
        Start time [s].
    """

    kind: Literal["heading_change"] = "heading_change"
    delta_deg: NonZeroFloat = Field(ge=-180.0, le=180.0, description="heading change [deg]")
    max_bank_deg: Float = Field(25.0, gt=0.0, le=45.0, description="bank limit [deg]")
    start_s: _StartS


class SpeedChange(_Maneuver):
    """Autothrottle speed change at constant altitude.

    Parameters
    ----------
    delta_kt : float
        Calibrated airspeed change [kt], nonzero.
    start_s : float
        Start time [s].
    """

    kind: Literal["speed_change"] = "speed_change"
    delta_kt: NonZeroFloat = Field(ge=-100.0, le=100.0, description="CAS change [kt]")
    start_s: _StartS


Maneuver = Annotated[
    Union[  # noqa: UP007
        Level, Turn, PitchDoublet, RollDoublet, AltitudeChange, HeadingChange, SpeedChange
    ],
    Field(discriminator="kind"),
]


# --------------------------------------------------------------------------- disturbances (D)


class Turbulence(_Frozen):
    """JSBSim turbulence.

    Parameters
    ----------
    model : {"milspec", "tustin"}
        JSBSim ``atmosphere/turb-type`` 3 (Milspec Dryden) or 4 (Tustin).
    severity : int
        ``atmosphere/turbulence/milspec/severity``: MIL-F-8785C
        probability-of-exceedance index 0..7 (0 off, 3 light, 4 moderate,
        6 severe). Above 2000 ft it alone sets the intensity.
    windspeed_20ft_kt : float
        Wind speed at 20 ft above ground [kt] (JSBSim takes ft/s: the plant
        converts); sets the intensity below 1000 ft. JSBSim's reference values:
        light 15 kt, moderate 30 kt, severe 45 kt.
    """

    model: Literal["milspec", "tustin"] = Field("milspec", description="JSBSim turbulence model")
    severity: Int = Field(ge=0, le=7, description="probability-of-exceedance index 0..7")
    windspeed_20ft_kt: Float = Field(ge=0.0, le=150.0, description="wind at 20 ft AGL [kt]")


class Gust(_Frozen):
    """A discrete ``1 - cos`` gust.

    Velocity ``amplitude_fps / 2 * (1 - cos(2 pi (t - start_s) / duration_s))``
    for ``start_s <= t <= start_s + duration_s``, zero otherwise.

    Parameters
    ----------
    start_s : float
        Start time [s].
    duration_s : float
        Gust length in time [s].
    amplitude_fps : float
        Peak gust velocity [ft/s].
    axis : {"vertical", "lateral", "longitudinal"}
        Direction of the gust velocity in the local frame: vertical positive up,
        lateral positive from the left (blowing towards the right of the initial
        heading), longitudinal positive head-on (against the initial heading).
    shape : {"one_minus_cosine"}
        Gust shape.
    """

    start_s: _StartS
    duration_s: Float = Field(gt=0.0, le=600.0, description="gust duration [s]")
    amplitude_fps: Float = Field(ge=-200.0, le=200.0, description="peak gust velocity [ft/s]")
    axis: Literal["vertical", "lateral", "longitudinal"] = "vertical"
    shape: Literal["one_minus_cosine"] = "one_minus_cosine"


class Disturbance(_Frozen):
    """One member of the disturbance set D.

    Parameters
    ----------
    id : str
        Unique id.
    turbulence : Turbulence or None
        Continuous turbulence, or none.
    gust : Gust or None
        A discrete gust, or none.
    sensor_noise_deg : float
        Standard deviation of white noise on the rod position measurement y [deg].
    """

    id: Identifier = Field(description="unique disturbance id")
    turbulence: Turbulence | None = None
    gust: Gust | None = None
    sensor_noise_deg: Float = Field(0.0, ge=0.0, le=5.0, description="noise std on y [deg]")


# --------------------------------------------------------------------------- faults (F)


class _Fault(_Frozen):
    #: name of the field holding the fault's amplitude (None: no amplitude)
    amplitude_field: ClassVar[str | None] = None

    id: Identifier = Field(description="unique fault id")
    onset_s: Float = Field(ge=0.0, description="fault onset time t_f [s]")
    maneuver: Identifier = Field(description="id of the maneuver flown with this fault")
    disturbances: tuple[Identifier, ...] | None = Field(
        None, min_length=1, description="ids of the disturbances flown with it; null: all"
    )

    @property
    def amplitude(self) -> float | None:
        """The fault's scalar size (signed, as configured); None for a jam."""
        if self.amplitude_field is None:
            return None
        return float(getattr(self, self.amplitude_field))

    def with_amplitude(self, value: float) -> _Fault:
        """A validated copy with amplitude magnitude ``value``, keeping the sign.

        Parameters
        ----------
        value : float
            New amplitude magnitude, > 0 (the C_LF bisection variable).

        Returns
        -------
        Fault
            The copy; range checks of the fault class apply.

        Raises
        ------
        ValueError
            For a jam (no amplitude), a non-positive ``value`` or one out of range.
        """
        if self.amplitude_field is None:
            raise ValueError(f"fault {self.id!r} ({self.kind}) has no amplitude")  # type: ignore[attr-defined]
        if not value > 0 or not math.isfinite(value):
            raise ValueError(f"amplitude magnitude must be positive and finite, got {value!r}")
        signed = math.copysign(float(value), getattr(self, self.amplitude_field))
        return type(self).model_validate({**self.model_dump(), self.amplitude_field: signed})


class Jam(_Fault):
    """The rod freezes at its position at fault onset."""

    kind: Literal["jam"] = "jam"


class Bias(_Fault):
    """A constant offset added to the actuator command from onset.

    Parameters
    ----------
    amplitude_deg : float
        Bias [deg], nonzero.
    """

    amplitude_field: ClassVar[str | None] = "amplitude_deg"
    kind: Literal["bias"] = "bias"
    amplitude_deg: NonZeroFloat = Field(ge=-30.0, le=30.0, description="bias [deg]")


class Runaway(_Fault):
    """A ramp added to the command from onset (hardover at the position limit).

    Parameters
    ----------
    rate_dps : float
        Ramp rate [deg/s], nonzero.
    """

    amplitude_field: ClassVar[str | None] = "rate_dps"
    kind: Literal["runaway"] = "runaway"
    rate_dps: NonZeroFloat = Field(ge=-100.0, le=100.0, description="runaway rate [deg/s]")


class Oscillation(_Fault):
    """A sinusoid added to the command from onset.

    Parameters
    ----------
    amplitude_deg : float
        Sine amplitude [deg], > 0.
    frequency_hz : float
        Frequency [Hz], > 0.
    """

    amplitude_field: ClassVar[str | None] = "amplitude_deg"
    kind: Literal["oscillation"] = "oscillation"
    amplitude_deg: Float = Field(gt=0.0, le=30.0, description="amplitude [deg]")
    frequency_hz: Float = Field(gt=0.0, le=50.0, description="frequency [Hz]")


class LossOfEffectiveness(_Fault):
    """The rod answers only ``1 - fraction`` of command changes from onset.

    From onset the rod tracks ``x_onset + (1 - fraction) (u - x_onset)`` (see
    :mod:`fddflight.plant.faults`); ``fraction = 1`` leaves it at ``x_onset``.

    Parameters
    ----------
    fraction : float
        Fraction of the response lost, in (0, 1].
    """

    amplitude_field: ClassVar[str | None] = "fraction"
    kind: Literal["loss_of_effectiveness"] = "loss_of_effectiveness"
    fraction: Float = Field(gt=0.0, le=1.0, description="fraction of the response lost")


Fault = Annotated[
    Union[Jam, Bias, Runaway, Oscillation, LossOfEffectiveness],  # noqa: UP007
    Field(discriminator="kind"),
]
