"""The residual generator and the online detector of a scenario's FDD configuration.

One builder for every user: the campaign's worker (the detector flown in the loop),
the evidence layer's trace sets (the residual the criteria are computed with),
``fddflight sim run`` and the benchmarks.
"""

from __future__ import annotations

import math
from typing import Any

from fddflight.fdd.detector import OnlineDetector
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.residual import LinearResidual

__all__ = ["build_detector", "fdd_with_eta", "residual_for"]


def residual_for(fdd_config: Any, dt_s: float) -> tuple[LinearResidual, float | None]:
    """The residual generator of an FDD config at step ``dt_s``, and its ``k0``.

    Parameters
    ----------
    fdd_config : FDDConfig
        The scenario's ``fdd`` section.
    dt_s : float
        Sample time [s].

    Returns
    -------
    (LinearResidual, float or None)
        The generator (paper eq. 26 discretised exactly for ``actuator_first_order``,
        else the configured transfer functions) and the actuator gain ``k0`` [1/s]
        a tuned pole ``a`` is rebuilt with (None when the residual is not first order).
    """
    res = fdd_config.residual
    if res.kind == "actuator_first_order":
        k0 = float(res.k0_1ps)
        return LinearResidual.actuator_first_order(a=float(res.a_1ps), k0=k0, dt=dt_s), k0
    if res.kind == "transfer_function":
        lin = LinearResidual.from_continuous(
            res.y_num, res.y_den, res.u_num, res.u_den, dt_s, method=res.method
        )
        return lin, None
    raise ValueError(f"unknown residual kind {res.kind!r}")  # pragma: no cover - closed union


def build_detector(fdd_config: Any, dt_s: float) -> OnlineDetector:
    """The online detector (:class:`~fddflight.fdd.detector.OnlineDetector`) of an FDD config.

    ``threshold: null`` (derive ``(1 + eps) J_f`` later) gives an infinite threshold
    online: theta and r are still logged, the alarm column stays False.
    """
    residual, _ = residual_for(fdd_config, dt_s)
    ev = fdd_config.evaluation
    narendra = Narendra(ev.alpha, ev.beta, ev.gamma_1ps, dt_s)
    threshold = math.inf if fdd_config.threshold is None else fdd_config.threshold
    return OnlineDetector(residual, narendra, threshold)


def fdd_with_eta(fdd_config: Any, eta: Any, threshold: float | None) -> Any:
    """The FDD config with ``eta`` (``{alpha, beta, gamma[, a]}`` or an
    :class:`~fddflight.fdd.criteria.Eta`) and ``threshold`` in place of its own,
    validated as the scenario's (so what is flown or exported is what a campaign with
    that eta would fly).

    Raises
    ------
    ValueError
        One line ``fdd.<field>: message`` (e.g. a pole ``a`` with a residual that is not
        first order).
    """
    from pydantic import ValidationError

    get = eta.get if isinstance(eta, dict) else (lambda k: getattr(eta, k))
    fdd = fdd_config.model_dump()
    fdd["evaluation"] = {
        "alpha": float(get("alpha")),
        "beta": float(get("beta")),
        "gamma_1ps": float(get("gamma")),
    }
    fdd["threshold"] = threshold
    a = get("a")
    if a is not None:
        if fdd["residual"]["kind"] != "actuator_first_order":
            raise ValueError("eta.a: a residual pole needs an actuator_first_order residual")
        fdd["residual"]["a_1ps"] = float(a)
    try:
        return type(fdd_config).model_validate(fdd)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(map(str, err["loc"]))
        raise ValueError(f"fdd.{loc}: {err['msg']}") from None
