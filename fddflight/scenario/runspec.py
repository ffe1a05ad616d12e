"""The unit of work shared by plant and campaign."""

from __future__ import annotations

import json
from typing import Any

from pydantic import Field

from .models import (
    Disturbance,
    EnvelopePoint,
    Fault,
    Gust,
    Identifier,
    Int,
    Maneuver,
    SimOptions,
    Turbulence,
    _Frozen,
)

__all__ = ["RunSpec"]


class RunSpec(_Frozen):
    """One closed-loop simulation: a point, a maneuver, a disturbance, maybe a fault.

    A frozen pydantic model: it pickles (for worker processes) and round-trips
    through ``model_dump_json`` / ``model_validate_json``.

    Parameters
    ----------
    run_id : str
        Stable id derived from the inputs (by the campaign).
    aircraft : str
        The aircraft folder flown (the scenario's ``aircraft``).
    point : EnvelopePoint
        Flight condition to trim at.
    maneuver : Maneuver
        What the autopilot / pilot flies.
    disturbance : Disturbance
        Turbulence, gust and sensor noise.
    fault : Fault or None
        The injected fault, None for a fault-free run.
    sim : SimOptions
        Step, duration, health limits.
    seed : int
        Seed of this run (turbulence, sensor noise).
    """

    run_id: str = Field(min_length=1, description="stable run id")
    aircraft: Identifier = Field(description="aircraft folder name")
    point: EnvelopePoint
    maneuver: Maneuver
    disturbance: Disturbance
    fault: Fault | None = None
    sim: SimOptions = Field(default_factory=SimOptions)
    seed: Int = Field(ge=0, le=2**63 - 1, description="run seed")

    def to_dict(self) -> dict[str, Any]:
        """Flat, JSON-able inputs: one column per leaf (runs table, Parquet metadata).

        Keys: ``run_id``, ``aircraft``, ``seed``, the four axes, then ``maneuver_*``,
        ``disturbance_*`` (``disturbance_turbulence_*``, ``disturbance_gust_*``, None
        when absent),
        ``fault_*`` and ``sim_*`` (``sim_health_*``), nested names joined by
        ``_``. ``maneuver_id``, ``maneuver_kind``, ``disturbance_id``,
        ``fault_id``, ``fault_kind``, ``fault_onset_s`` and ``fault_amplitude``
        (signed scalar size, None for a jam) are always present (None for a
        fault-free run). ``fault.maneuver`` and ``fault.disturbances`` (expansion
        filters, not run inputs) are left out.
        """
        out: dict[str, Any] = {"run_id": self.run_id, "aircraft": self.aircraft, "seed": self.seed}
        out.update(self.point.as_dict())
        out.update(_flatten("maneuver", self.maneuver.model_dump(mode="json")))
        disturbance = self.disturbance.model_dump(mode="json")
        # absent turbulence / gust still give their columns (None): a stable schema
        for key, model in (("turbulence", Turbulence), ("gust", Gust)):
            if disturbance[key] is None:
                disturbance[key] = dict.fromkeys(model.model_fields)
        out.update(_flatten("disturbance", disturbance))
        out.update({"fault_id": None, "fault_kind": None, "fault_onset_s": None})
        out["fault_amplitude"] = None
        if self.fault is not None:
            dumped = self.fault.model_dump(mode="json", exclude={"maneuver", "disturbances"})
            out.update(_flatten("fault", dumped))
            out["fault_amplitude"] = self.fault.amplitude
        out.update(_flatten("sim", self.sim.model_dump(mode="json")))
        return out


def _flatten(prefix: str, value: Any) -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(_flatten(f"{prefix}_{key}", item))
        return out
    if isinstance(value, list):
        return {prefix: json.dumps(value)}
    return {prefix: value}
