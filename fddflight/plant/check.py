"""Checks of an aircraft's closed loop against physics and JSBSim's own trim.

:func:`compare_turn` flies a steady coordinated turn in the closed loop and trims the
same aircraft at the same point, bank and heading with JSBSim's turn trim
(``simulation/do_simple_trim = 5``), an independent peer: the control law must settle
on the state JSBSim finds (load factor, elevator, angle of attack). Used by the tests
and by ``fddflight aircraft check``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fddflight.plant.aircraft import create_fdm, load_patch
from fddflight.plant.sim import RunStatus, simulate
from fddflight.plant.trim import TurnTrim, turn_trim

#: the peer check's tolerances (issue 11): load factor, elevator, angle of attack
TURN_TOLERANCES = {"load_factor_rel": 0.003, "elevator_deg": 0.1, "alpha_deg": 0.1}


@dataclass(frozen=True)
class TurnComparison:
    """The closed loop's settled turn beside JSBSim's turn trim at the same heading."""

    status: str
    reason: str
    load_factor: float
    elevator_deg: float
    alpha_deg: float
    heading_deg: float
    altitude_loss_ft: float  #: largest drop below the trimmed altitude over the run
    altitude_drift_ft: float  #: altitude change over the averaging window
    peer: TurnTrim

    @property
    def load_factor_error(self) -> float:
        """Relative load-factor difference, closed loop over peer, minus one."""
        return self.load_factor / self.peer.load_factor - 1.0

    @property
    def elevator_error_deg(self) -> float:
        return self.elevator_deg - self.peer.elevator_deg

    @property
    def alpha_error_deg(self) -> float:
        return self.alpha_deg - self.peer.alpha_deg

    def failures(self, tol: dict[str, float] = TURN_TOLERANCES) -> list[str]:
        """What is out of tolerance, one phrase each (empty: the turn agrees)."""
        out = []
        if self.status != RunStatus.OK.value:
            return [f"the closed-loop turn {self.status}: {self.reason}"]
        if abs(self.load_factor_error) > tol["load_factor_rel"]:
            out.append(
                f"load factor {self.load_factor:.4f} vs JSBSim's {self.peer.load_factor:.4f} "
                f"({100 * self.load_factor_error:+.2f} %, limit {100 * tol['load_factor_rel']:g} %)"
            )
        if abs(self.elevator_error_deg) > tol["elevator_deg"]:
            out.append(
                f"elevator {self.elevator_deg:.3f} deg vs JSBSim's {self.peer.elevator_deg:.3f} deg"
            )
        if abs(self.alpha_error_deg) > tol["alpha_deg"]:
            out.append(f"alpha {self.alpha_deg:.3f} deg vs JSBSim's {self.peer.alpha_deg:.3f} deg")
        return out


def compare_turn(
    aircraft: str,
    point,
    bank_deg: float = 30.0,
    direction: str = "left",
    duration_s: float = 60.0,
    window_s: float = 10.0,
) -> TurnComparison:
    """Fly a held turn (rolled in at 2 s) and compare its last ``window_s`` with the peer.

    The closed loop is averaged over the window; JSBSim's turn trim is taken at the
    window's mean heading (the Earth's rotation makes the load factor depend on it).
    """
    from fddflight.scenario import RunSpec, SimOptions
    from fddflight.scenario.models import Disturbance, Turn

    run = RunSpec(
        run_id=f"turn-check-{aircraft}",
        aircraft=aircraft,
        seed=1,
        point=point,
        maneuver=Turn(id="turn", bank_deg=bank_deg, direction=direction, start_s=2.0),
        disturbance=Disturbance(id="calm"),
        sim=SimOptions(duration_s=duration_s),
    )
    result = simulate(run)
    c = result.columns
    sign = 1.0 if direction == "right" else -1.0
    patch = load_patch(aircraft)
    if result.status is not RunStatus.OK or result.n_rows == 0:
        nan = math.nan
        peer = turn_trim(create_fdm(aircraft), point, sign * bank_deg, 0.0, patch)
        return TurnComparison(
            result.status.value, result.reason, nan, nan, nan, nan, nan, nan, peer
        )
    window = c["t_s"] >= c["t_s"][-1] - window_s
    heading = math.degrees(np.angle(np.mean(np.exp(1j * np.radians(c["heading_deg"][window])))))
    peer = turn_trim(create_fdm(aircraft), point, sign * bank_deg, heading, patch)
    h = c["altitude_ft"]
    return TurnComparison(
        status=result.status.value,
        reason=result.reason,
        load_factor=float(np.mean(c["load_factor"][window])),
        elevator_deg=float(np.mean(c["x_deg"][window])),
        alpha_deg=float(np.mean(c["alpha_deg"][window])),
        heading_deg=heading,
        altitude_loss_ft=float(h[0] - np.min(h)),
        altitude_drift_ft=float(h[window][-1] - h[window][0]),
        peer=peer,
    )
