"""The online detector of a scenario's FDD configuration (residual, evaluation, threshold)."""

from __future__ import annotations

import math
from typing import Any


def build_detector(fdd_config: Any, dt_s: float) -> Any:
    """The online detector (``fddflight.fdd.detector.OnlineDetector``) for an FDD config.

    ``threshold: null`` (derive ``(1 + eps) J_f`` later) gives an infinite threshold
    online: theta and r are still logged, the alarm column stays False.
    """
    from fddflight.fdd.detector import OnlineDetector
    from fddflight.fdd.evaluation import Narendra
    from fddflight.fdd.residual import LinearResidual

    res = fdd_config.residual
    if res.kind == "actuator_first_order":
        residual = LinearResidual.actuator_first_order(a=res.a_1ps, k0=res.k0_1ps, dt=dt_s)
    elif res.kind == "transfer_function":
        residual = LinearResidual.from_continuous(
            res.y_num, res.y_den, res.u_num, res.u_den, dt_s, method=res.method
        )
    else:  # pragma: no cover - the scenario union is closed
        raise ValueError(f"unknown residual kind {res.kind!r}")
    ev = fdd_config.evaluation
    narendra = Narendra(ev.alpha, ev.beta, ev.gamma_1ps, dt_s)
    threshold = math.inf if fdd_config.threshold is None else fdd_config.threshold
    return OnlineDetector(residual, narendra, threshold)
