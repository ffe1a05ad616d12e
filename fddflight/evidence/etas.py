"""Labelled etas and the one way to find a results folder's etas, in one order.

:func:`discover_etas` lists what every stage verifies and shows: the nominal eta first
(``tuning/nominal.json`` when the tuning wrote it, else the scenario's
``fdd.evaluation``), then every tuned eta of the default tuning ``tuning/<problem>.json``
in the order of ``scenario.tuning.problems`` (then any other file of it by name), then
every named tuning ``tunings/<name>/<problem>.json`` (``fddflight tune DIR --name
NAME``), names sorted, each in the same problem order. Table 2, the report, the
per-run results tables, ``fddflight check``, ``fddflight export`` and ``campaign
status`` all use this order.

Labels are stable, user-visible names: ``nominal``; ``<problem>`` (``min_cdt``) for the
default tuning; ``<name>/<problem>`` (``fast/min_cdt``) for a named tuning. A named
tuning's ``nominal.json`` is the scenario's eta again and is not listed twice.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fddflight.evidence.traces import EvidenceError
from fddflight.fdd.criteria import Eta
from fddflight.store import location

__all__ = [
    "TUNINGS_DIR",
    "TUNING_DIR",
    "LabelledEta",
    "check_tuning_name",
    "discover_etas",
    "eta_label",
    "tuning_dir",
    "eta_from_mapping",
    "load_eta_file",
    "named_tunings",
    "nominal_eta",
]

#: where the tuning stage writes its etas inside a results folder (the default tuning)
TUNING_DIR = "tuning"
#: where named tunings go: ``tunings/<name>/`` (same files as ``tuning/``)
TUNINGS_DIR = "tunings"
#: a tuning name: a letter or digit, then letters, digits, ``_``, ``-``, ``.``
TUNING_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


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
    def tuning_name(self) -> str | None:
        """The named tuning this eta comes from (``fast`` of ``fast/min_cdt``); None for
        the nominal and the default tuning."""
        return self.label.split("/", 1)[0] if "/" in self.label else None

    @property
    def problem(self) -> str:
        """The problem part of the label (``min_cdt`` of ``fast/min_cdt``)."""
        return self.label.rsplit("/", 1)[-1]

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
    path = location(path)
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


def check_tuning_name(name: str) -> str:
    """``name`` if it is a valid tuning name (:data:`TUNING_NAME_RE`), else ValueError."""
    if not TUNING_NAME_RE.match(name) or name in (".", ".."):
        raise ValueError(
            f"tuning name {name!r}: use letters, digits, '_', '-' and '.' (up to 64), "
            "starting with a letter or digit"
        )
    return name


def tuning_dir(root: str | os.PathLike[str], name: str | None = None) -> Path:
    """The folder of a tuning: ``tuning/`` (default) or ``tunings/<name>/``."""
    if name is None:
        return location(root) / TUNING_DIR
    return location(root) / TUNINGS_DIR / check_tuning_name(name)


def eta_label(problem: str, name: str | None = None) -> str:
    """The stable label of a tuned eta: ``problem`` or ``<name>/<problem>``."""
    return problem if name is None else f"{name}/{problem}"


def _tuning_files(folder: Path, scenario: Any) -> list[Path]:
    files = sorted(p for p in folder.glob("*.json") if not p.name.startswith("."))
    order = list(scenario.tuning.problems) if scenario.tuning is not None else []
    files.sort(key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.stem))
    return files


def named_tunings(root: str | os.PathLike[str]) -> list[str]:
    """Names of the folder's named tunings (``tunings/<name>/``), sorted."""
    base = location(root) / TUNINGS_DIR
    if not base.is_dir():
        return []
    return sorted(p.name for p in base.iterdir() if p.is_dir() and TUNING_NAME_RE.match(p.name))


def discover_etas(root: str | os.PathLike[str], scenario: Any) -> list[LabelledEta]:
    """The nominal eta, then every tuned one (see the module docstring for the order).

    Files of a tuning folder without a valid ``eta`` (tables, the Pareto front) are
    skipped. The nominal keeps the scenario's fixed threshold when its eta is the
    scenario's.
    """
    own = nominal_eta(scenario)
    out = [own]
    folders: list[tuple[str | None, Path]] = [(None, tuning_dir(root))]
    folders += [(n, tuning_dir(root, n)) for n in named_tunings(root)]
    for name, folder in folders:
        if not folder.is_dir():
            continue
        rel = folder.relative_to(location(root)).as_posix()
        for path in _tuning_files(folder, scenario):
            if name is not None and path.stem == "nominal":
                continue  # the scenario's eta again: listed once, as "nominal"
            try:
                spec = load_eta_file(path, scenario, label=eta_label(path.stem, name))
            except EvidenceError:
                continue
            spec = dataclasses.replace(spec, source=f"{rel}/{path.name}")
            if path.stem == "nominal":
                thr = own.threshold if spec.eta == own.eta else None
                out[0] = LabelledEta("nominal", spec.eta, spec.source, thr, (), spec.tuning)
            else:
                out.append(spec)
    return out
