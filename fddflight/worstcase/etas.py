"""The etas the worst-case search verifies: the nominal one and every tuned one."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fddflight.scenario import Scenario


class WorstCaseError(ValueError):
    """The worst-case search cannot run (no campaign results, bad eta file, ...)."""


# --------------------------------------------------------------------------- etas


@dataclass(frozen=True)
class EtaSpec:
    """One parameter vector eta to verify.

    ``label`` names it in the tables (``nominal`` or the tuning problem), ``source``
    says where it came from, ``tuning`` holds the tuning file's ``criteria`` (grid
    values, cross-checked against ours).
    """

    label: str
    alpha: float
    beta: float
    gamma: float
    a: float | None = None
    source: str = ""
    tuning: Mapping[str, Any] | None = None

    @property
    def eta(self) -> dict[str, float | None]:
        return {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma, "a": self.a}

    def key(self) -> tuple[float, float, float, float | None]:
        return (self.alpha, self.beta, self.gamma, self.a)

    def fdd_eta(self) -> Any:
        from fddflight.fdd.criteria import Eta

        return Eta(self.alpha, self.beta, self.gamma, self.a)

    def text(self) -> str:
        s = f"{_g(self.alpha)};{_g(self.beta)};{_g(self.gamma)}"
        return s + (f"; a={_g(self.a)}" if self.a is not None else "")


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def nominal_eta(scenario: Scenario) -> EtaSpec:
    """The scenario's own eta (``fdd.evaluation``; the residual pole as configured)."""
    ev = scenario.fdd.evaluation
    return EtaSpec(
        "nominal", float(ev.alpha), float(ev.beta), float(ev.gamma_1ps), None, "scenario fdd"
    )


def load_eta_file(
    path: str | os.PathLike[str], scenario: Scenario, label: str | None = None
) -> EtaSpec:
    """An eta from a tuning result ``{"eta": {alpha, beta, gamma, a?}, "criteria": ...}``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise WorstCaseError(f"{path}: cannot read an eta: {exc}") from None
    eta = data.get("eta") if isinstance(data, dict) else None
    if not isinstance(eta, dict) or not {"alpha", "beta", "gamma"} <= set(eta):
        raise WorstCaseError(f"{path}: no 'eta' with alpha, beta and gamma")
    try:
        alpha, beta, gamma = (float(eta[k]) for k in ("alpha", "beta", "gamma"))
        a = None if eta.get("a") is None else float(eta["a"])
    except (TypeError, ValueError):
        raise WorstCaseError(f"{path}: eta values must be numbers") from None
    if a is not None and scenario.fdd.residual.kind != "actuator_first_order":
        raise WorstCaseError(f"{path}: eta.a needs an actuator_first_order residual")
    if min(alpha, beta, gamma) < 0 or (alpha == 0 and beta == 0) or (a is not None and a <= 0):
        raise WorstCaseError(f"{path}: invalid eta {eta}")
    criteria = data.get("criteria") if isinstance(data.get("criteria"), dict) else None
    return EtaSpec(label or path.stem, alpha, beta, gamma, a, str(path), criteria)


def find_etas(scenario: Scenario, root: str | os.PathLike[str]) -> list[EtaSpec]:
    """Nominal first (``tuning/nominal.json`` when present), then every tuned eta.

    Tuned etas come from ``<root>/tuning/*.json`` files holding an ``eta`` mapping,
    in the order of ``scenario.tuning.problems``, then by name; other JSON files
    there (no ``eta``) are skipped.
    """
    tuning = Path(root) / "tuning"
    out = [nominal_eta(scenario)]
    if not tuning.is_dir():
        return out
    files = sorted(tuning.glob("*.json"))
    order = list(scenario.tuning.problems) if scenario.tuning is not None else []
    files.sort(key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.stem))
    for path in files:
        try:
            spec = load_eta_file(path, scenario)
        except WorstCaseError:
            continue
        if path.stem == "nominal":
            out[0] = spec
        else:
            out.append(spec)
    return out
