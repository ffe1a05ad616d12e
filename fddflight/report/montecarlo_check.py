"""``fddflight check`` verdicts of the Monte Carlo requirements.

``requirements.max_false_alarm_per_hour`` and ``requirements.max_missed_probability``
are gated on the *upper confidence bounds* of ``montecarlo/estimates.json``
(overall group, the eta in use): the one-sided Clopper-Pearson bound of the false-alarm
rate per flight hour, and of the probability of no detection within ``t_d``. A stated
requirement without estimates for this eta and this ``montecarlo`` section fails (a
gate over draws not flown proves nothing); a scenario stating neither adds nothing.

The verdicts are plain dicts (``id, title, passed, message, details``), so this module
depends on nothing of the report.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from fddflight.evidence.layout import MONTECARLO_DIR as MC_DIR
from fddflight.store import Location, location

__all__ = ["montecarlo_verdicts"]

MAX_DETAILS = 20


def _f(v: Any) -> float:
    return float(v) if v is not None else math.nan


def _same_eta(entry: dict[str, Any], eta: Any) -> bool:
    for name in ("alpha", "beta", "gamma"):
        if not math.isclose(_f(entry.get(name)), float(getattr(eta, name)), rel_tol=1e-9):
            return False
    a, b = entry.get("a"), getattr(eta, "a", None)
    return (a is None and b is None) or (
        a is not None and b is not None and math.isclose(float(a), float(b), rel_tol=1e-9)
    )


def _load(root: Location, scenario: Any, labels: Sequence[str], eta: Any) -> tuple[Any, str]:
    """(estimates of the eta's groups, "") or (None, why not)."""
    path = root / MC_DIR / "estimates.json"
    if scenario.montecarlo is None:
        return None, "the scenario has no montecarlo section"
    if not path.exists():
        return None, f"no Monte Carlo estimates ({path} missing): run fddflight montecarlo {root}"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return None, f"{path}: unreadable ({exc})"
    if data.get("montecarlo") != scenario.montecarlo.model_dump(mode="json"):
        return None, f"{path}: made with another montecarlo section: rerun fddflight montecarlo"
    if _f((data.get("settings") or {}).get("t_d")) != float(scenario.requirements.t_d_s):
        return None, f"{path}: made with another requirements.t_d_s: rerun fddflight montecarlo"
    entry = next(
        (e for e in data.get("etas", []) if e.get("label") in labels and _same_eta(e, eta)), None
    )
    if entry is None:
        return None, f"{path}: holds no estimates for this eta: rerun fddflight montecarlo"
    groups = [r for r in data.get("estimates", []) if r.get("eta") == entry["label"]]
    if not any(r.get("group") == "overall" for r in groups):
        return None, f"{path}: no overall estimate for eta {entry['label']}"
    return groups, ""


def montecarlo_verdicts(
    root: str | Location, scenario: Any, labels: Sequence[str], eta: Any
) -> list[dict[str, Any]]:
    """Verdicts of the stated Monte Carlo requirements for the eta in use.

    Parameters
    ----------
    root : path
        The campaign's results folder.
    scenario : Scenario
    labels : sequence of str
        The eta's labels (``EtaChoice.labels``).
    eta : Eta
        Its parameters (estimates made for other values do not count).
    """
    req = scenario.requirements
    wanted = []
    if req.max_false_alarm_per_hour is not None:
        wanted.append(("mc_false_alarm", float(req.max_false_alarm_per_hour)))
    if req.max_missed_probability is not None:
        wanted.append(("mc_missed", float(req.max_missed_probability)))
    if not wanted:
        return []
    groups, why = _load(location(root), scenario, labels, eta)
    out = []
    for rid, limit in wanted:
        if rid == "mc_false_alarm":
            title = f"false alarms <= {limit:g} per flight hour (Monte Carlo bound)"
        else:
            title = f"P(missed within t_d) <= {limit:g} (Monte Carlo bound)"
        if groups is None:
            out.append({"id": rid, "title": title, "passed": False, "message": why})
            continue
        overall = next(r for r in groups if r["group"] == "overall")
        conf = None
        if rid == "mc_false_alarm":
            fa = overall.get("false_alarm")
            if not fa:
                out.append(
                    {"id": rid, "title": title, "passed": False, "message": "no fault-free draws"}
                )
                continue
            value, conf = _f(fa["rate_per_hour_upper"]), fa["confidence"]
            strat = overall.get("tail_by_case") or {}
            msg = (
                f"{fa['k']} of {fa['n']} fault-free draws ({fa['exposure_hours']:.3g} h) reach "
                f"J_th {_f(overall['J_th']):.4g}: rate <= {value:.3g}/h at {100 * conf:g} % "
                f"(required <= {limit:g}/h)"
            )
            pooled = (overall.get("tail") or {}).get("exceedance")
            if pooled:
                fam = pooled["preferred"]
                rate = _f(pooled[fam]["rate_per_hour"])
                msg += (
                    f"; fitted tails at J_th: pooled {fam} {rate:.3g}/h "
                    f"({_f(pooled[fam]['expected']):.3g} alarms expected, "
                    f"{overall['tail']['observed']} seen)"
                )
            if strat.get("preferred"):
                pref = strat["preferred"]
                msg += (
                    f", per case {_f(pref['rate_per_hour']):.3g}/h "
                    f"({_f(pref['expected_in_sample']):.3g} expected)"
                )
            key = ("false_alarm", "rate_per_hour_upper")
        else:
            m = overall.get("missed")
            if not m:
                out.append(
                    {"id": rid, "title": title, "passed": False, "message": "no fault draws"}
                )
                continue
            value, conf = _f(m["upper_one_sided"]), m["confidence"]
            msg = (
                f"{m['k']} of {m['n']} fault draws not detected within t_d = {m['t_d']:g} s: "
                f"P <= {value:.3g} at {100 * conf:g} % (required <= {limit:g})"
            )
            key = ("missed", "upper_one_sided")
        # where the events are (a small group's bound reflects its size, not a finding)
        details = []
        for r in groups:
            got = r.get(key[0])
            if r["group"] in ("overall", "point") or not got or not got["k"]:
                continue
            details.append(
                f"{r['group']} {r['key']}: {got['k']} of {got['n']}, bound {_f(got[key[1]]):.3g}"
            )
        for r in groups:
            got = r.get(key[0])
            if r["group"] == "point" and got and got["k"]:
                where = ", ".join(f"{k} {v:g}" for k, v in (r.get("point") or {}).items())
                details.append(f"point {r['key']} ({where}): {got['k']} of {got['n']}")
        out.append(
            {
                "id": rid,
                "title": title,
                "passed": bool(value <= limit),
                "message": msg,
                "details": details[:MAX_DETAILS],
            }
        )
    return out
