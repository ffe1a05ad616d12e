"""Labelled etas and the one way to find a results folder's etas, in one order.

:func:`discover_etas` lists what every stage verifies and shows: the nominal eta first
(``tuning/nominal.json`` when the tuning wrote it, else the scenario's
``fdd.evaluation``), then every tuned eta of ``tuning/<problem>.json`` in the order of
``scenario.tuning.problems``, then any other tuning file by name. Table 2, the report,
the per-run results tables and ``fddflight check`` all use this order.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fddflight.evidence.traces import EvidenceError
from fddflight.fdd.criteria import Eta

__all__ = [
    "TUNING_DIR",
    "LabelledEta",
    "discover_etas",
    "eta_from_mapping",
    "load_eta_file",
    "nominal_eta",
]

#: where the tuning stage writes its etas inside a results folder
TUNING_DIR = "tuning"


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


@dataclass(frozen=True)
class LabelledEta:
    """One parameter vector eta with its name and origin.

    Attributes
    ----------
    label : str
        ``nominal``, a tuning problem (``min_cdt``, ...) or a given name.
    eta : Eta
        ``(alpha, beta, gamma, a)``; ``a`` None keeps the scenario's residual pole.
    source : str
        Where it came from (``tuning/min_cdt.json``, ``scenario fdd``, ...).
    threshold : float or None
        A fixed ``J_th`` (the scenario's ``fdd.threshold``, with its own eta only);
        None: ``(1 + eps) J_f`` of the grid.
    aliases : tuple of str
        Other labels of the same eta.
    tuning : mapping or None
        The tuning file's ``criteria`` (what the tuning stage wrote for it).
    """

    label: str
    eta: Eta
    source: str = ""
    threshold: float | None = None
    aliases: tuple[str, ...] = ()
    tuning: Mapping[str, Any] | None = None

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.label, *self.aliases)

    @property
    def alpha(self) -> float:
        return self.eta.alpha

    @property
    def beta(self) -> float:
        return self.eta.beta

    @property
    def gamma(self) -> float:
        return self.eta.gamma

    @property
    def a(self) -> float | None:
        return self.eta.a

    def key(self) -> tuple[float, float, float, float | None]:
        return (self.eta.alpha, self.eta.beta, self.eta.gamma, self.eta.a)

    def as_dict(self) -> dict[str, float | None]:
        return {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma, "a": self.a}

    def text(self) -> str:
        """``alpha;beta;gamma`` (and ``; a=...``) as Table 1 and Table 2 print it."""
        s = f"{_g(self.alpha)};{_g(self.beta)};{_g(self.gamma)}"
        return s + (f"; a={_g(self.a)}" if self.a is not None else "")

    def describe(self) -> str:
        e = self.eta
        a = "" if e.a is None else f"; a={e.a:.4g}"
        name = " = ".join(self.labels)
        return f"{name} (alpha={e.alpha:.4g}; beta={e.beta:.4g}; gamma={e.gamma:.4g}{a})"


def eta_from_mapping(obj: Mapping[str, Any]) -> Eta:
    """An :class:`Eta` from ``{alpha, beta, gamma[, a]}`` (``gamma_1ps``/``a_1ps`` too)."""
    raw = dict(obj)
    if "gamma_1ps" in raw and "gamma" not in raw:
        raw["gamma"] = raw.pop("gamma_1ps")
    if "a_1ps" in raw and "a" not in raw:
        raw["a"] = raw.pop("a_1ps")
    keep = {k: raw[k] for k in ("alpha", "beta", "gamma", "a") if k in raw and raw[k] is not None}
    return Eta.coerce(keep)


def nominal_eta(scenario: Any) -> LabelledEta:
    """The scenario's own eta (``fdd.evaluation``, its fixed threshold if any)."""
    ev = scenario.fdd.evaluation
    thr = scenario.fdd.threshold
    return LabelledEta(
        "nominal",
        Eta(float(ev.alpha), float(ev.beta), float(ev.gamma_1ps), None),
        "scenario fdd",
        None if thr is None else float(thr),
    )


def load_eta_file(
    path: str | os.PathLike[str], scenario: Any, label: str | None = None
) -> LabelledEta:
    """The eta of a tuning result ``{"eta": {alpha, beta, gamma, a?}, "criteria": ...}``.

    Raises
    ------
    EvidenceError
        Unreadable file, no eta, non-numbers, an invalid eta, or a pole ``a`` with a
        residual that is not first order.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise EvidenceError(f"{path}: cannot read an eta: {exc}") from None
    eta = data.get("eta") if isinstance(data, dict) else None
    if not isinstance(eta, dict) or not {"alpha", "beta", "gamma"} <= set(eta):
        raise EvidenceError(f"{path}: no 'eta' with alpha, beta and gamma")
    try:
        alpha, beta, gamma = (float(eta[k]) for k in ("alpha", "beta", "gamma"))
        a = None if eta.get("a") is None else float(eta["a"])
    except (TypeError, ValueError):
        raise EvidenceError(f"{path}: eta values must be numbers") from None
    if a is not None and scenario.fdd.residual.kind != "actuator_first_order":
        raise EvidenceError(f"{path}: eta.a needs an actuator_first_order residual")
    if (
        not all(math.isfinite(v) for v in (alpha, beta, gamma))
        or min(alpha, beta, gamma) < 0
        or (alpha == 0 and beta == 0)
        or (a is not None and not a > 0)
    ):
        raise EvidenceError(f"{path}: invalid eta {eta}")
    criteria = data.get("criteria") if isinstance(data.get("criteria"), dict) else None
    return LabelledEta(
        label or path.stem, Eta(alpha, beta, gamma, a), str(path), None, (), criteria
    )


def discover_etas(root: str | os.PathLike[str], scenario: Any) -> list[LabelledEta]:
    """The nominal eta, then every tuned one (see the module docstring for the order).

    Files of ``tuning/`` without a valid ``eta`` (tables, the Pareto front) are skipped.
    The nominal keeps the scenario's fixed threshold when its eta is the scenario's.
    """
    tuning = Path(root) / TUNING_DIR
    own = nominal_eta(scenario)
    out = [own]
    if not tuning.is_dir():
        return out
    files = sorted(p for p in tuning.glob("*.json") if not p.name.startswith("."))
    order = list(scenario.tuning.problems) if scenario.tuning is not None else []
    files.sort(key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.stem))
    for path in files:
        try:
            spec = load_eta_file(path, scenario)
        except EvidenceError:
            continue
        spec = dataclasses.replace(spec, source=f"{TUNING_DIR}/{path.name}")
        if path.stem == "nominal":
            thr = own.threshold if spec.eta == own.eta else None
            out[0] = LabelledEta("nominal", spec.eta, spec.source, thr, (), spec.tuning)
        else:
            out.append(spec)
    return out
