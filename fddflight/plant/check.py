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


#: the number of checks check_aircraft makes when every step could run
CHECKS = 6
#: a 30 deg turn "holds altitude" when its roll-in loses less than this
MAX_TURN_ALTITUDE_LOSS_FT = 30.0


@dataclass(frozen=True)
class CheckItem:
    """One line of ``fddflight aircraft check``: what, whether it passed, the numbers."""

    name: str
    ok: bool
    detail: str


def check_aircraft(aircraft: str, reference, corners) -> list[CheckItem]:
    """The checks of docs/aircraft.md for one aircraft folder, in order.

    1. the model loads (patched from the installed jsbsim package);
    2. the pitch channel is redirected: after the hand-over, Python's elevator
       property drives ``fcs/elevator-pos-rad`` and the FCS no longer does;
    3. the configuration is clean after trim (gear up, flaps and speedbrake in);
    4. it trims at every corner (and the reference);
    5. a 30 deg turn each way holds altitude and agrees with JSBSim's turn trim.

    Parameters
    ----------
    aircraft : str
        Aircraft folder name.
    reference, corners
        Envelope points (the scenario's reference and its corners).
    """
    from fddflight.plant.trim import TrimError, trim

    items: list[CheckItem] = []
    try:
        fdm = create_fdm(aircraft)
        patch = load_patch(aircraft)
    except Exception as exc:  # reported, not raised: the check says what failed
        return [CheckItem("model loads", False, f"{type(exc).__name__}: {exc}")]
    items.append(CheckItem("model loads", True, f"{patch.base_model} patched as {aircraft}"))
    try:
        tr = trim(fdm, reference, patch=patch)
    except TrimError as exc:
        return [*items, CheckItem("trims at the reference", False, str(exc))]
    # Redirected pitch channel: move the pilot's stick and Python's input apart.
    probe = tr.elevator_rad + math.radians(1.0)
    fdm[patch.external_input] = probe
    fdm[patch.select] = 1.0
    fdm["fcs/elevator-cmd-norm"] = -0.5
    fdm.run()
    got = fdm["fcs/elevator-pos-rad"]
    items.append(
        CheckItem(
            "pitch channel redirected",
            abs(got - probe) < 1e-9,
            f"fcs/elevator-pos-rad follows {patch.external_input} "
            f"({math.degrees(got):.3f} deg for {math.degrees(probe):.3f} deg, stick ignored)",
        )
    )
    config = {c.column: getattr(tr, c.column) for c in patch.configuration}
    items.append(
        CheckItem(
            "clean configuration (gear up)",
            all(config[c.column] == c.value for c in patch.configuration),
            ", ".join(f"{k} {v:g}" for k, v in config.items()),
        )
    )
    failed = []
    for point in (*corners, reference):
        try:
            trim(create_fdm(aircraft), point, patch=patch)
        except TrimError as exc:
            failed.append(str(exc))
    items.append(
        CheckItem(
            f"trims at the {len(corners)} corners and the reference",
            not failed,
            failed[0] if failed else f"{len(corners) + 1} points trimmed",
        )
    )
    for direction in ("left", "right"):
        cmp = compare_turn(aircraft, reference, 30.0, direction)
        problems = cmp.failures()
        if not problems and cmp.altitude_loss_ft > MAX_TURN_ALTITUDE_LOSS_FT:
            problems = [
                f"loses {cmp.altitude_loss_ft:.1f} ft at roll-in "
                f"(limit {MAX_TURN_ALTITUDE_LOSS_FT:g} ft)"
            ]
        items.append(
            CheckItem(
                f"30 deg turn {direction} holds altitude, matches JSBSim's turn trim",
                not problems,
                "; ".join(problems)
                or (
                    f"roll-in loss {cmp.altitude_loss_ft:.1f} ft; load factor "
                    f"{100 * cmp.load_factor_error:+.2f} %, elevator "
                    f"{cmp.elevator_error_deg:+.3f} deg, alpha {cmp.alpha_error_deg:+.3f} deg"
                ),
            )
        )
    return items
