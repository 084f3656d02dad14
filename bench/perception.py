"""E5: the live loops against the published perception limits (spec 07). Pure.

Published limits: a force-feedback delay is perceived from 9 ms and hinders the task from
16 ms; a motion-to-pixel delay (the operator moves → sees the result) has a budget of 133,
158 and 208 ms (the three published thresholds). The loops suite (``bench/loops.py``) measures
on this machine, live and with no added delay:

- loop **A** (device sample → force written): the force the operator feels is the twin's
  predicted force, rendered locally, so A is the force-feedback delay whatever the network;
- loop **B** (operator sample sent → robot commanded → remote sample → twin updated): what the
  operator sees of the remote's response, the software part of motion-to-pixel; over a link,
  the link's added round trip comes on top (``profiles``: added RTT per emulator profile,
  e.g. from the netem suite), and the display's own latency is not measured here.

:func:`perception_budget` checks each available figure (mean, p50, p99) against each limit and
says which hold; a figure the loops result lacks is reported missing, never assumed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

FORCE_LIMITS_MS = ((9.0, "force perceived"), (16.0, "force hinders"))
MOTION_TO_PIXEL_LIMITS_MS = (
    (133.0, "motion-to-pixel 133 ms"),
    (158.0, "motion-to-pixel 158 ms"),
    (208.0, "motion-to-pixel 208 ms"),
)
FIGURES = ("mean", "p50", "p99")


def _value(metrics: Mapping[str, Any], loop: str, figure: str) -> float | None:
    v = metrics.get(f"loop_{loop}_{figure}_ms")
    if isinstance(v, bool) or not isinstance(v, int | float) or v != v:
        return None
    return float(v)


def perception_budget(
    metrics: Mapping[str, Any], profiles: Mapping[str, float] | None = None
) -> list[dict[str, Any]]:
    """One row per (loop, profile, limit, figure): ``{"loop", "profile", "limit", "limit_ms",
    "figure", "value_ms", "holds"}`` — ``value_ms`` None (and ``holds`` None) when the loops
    result lacks that figure. ``metrics`` is the loops suite's; ``profiles`` maps a profile
    name to the round trip it adds (ms) to loop B (default: none added, ``"no added delay"``)."""
    rows: list[dict[str, Any]] = []
    for limit_ms, limit in FORCE_LIMITS_MS:
        for fig in FIGURES:
            v = _value(metrics, "a", fig)
            rows.append(
                {
                    "loop": "A",
                    "profile": "any (local force)",
                    "limit": limit,
                    "limit_ms": limit_ms,
                    "figure": fig,
                    "value_ms": v,
                    "holds": None if v is None else v <= limit_ms,
                }
            )
    for name, rtt_ms in (profiles or {"no added delay": 0.0}).items():
        for limit_ms, limit in MOTION_TO_PIXEL_LIMITS_MS:
            for fig in FIGURES:
                v = _value(metrics, "b", fig)
                total = None if v is None else v + float(rtt_ms)
                rows.append(
                    {
                        "loop": "B",
                        "profile": name,
                        "limit": limit,
                        "limit_ms": limit_ms,
                        "figure": fig,
                        "value_ms": total,
                        "holds": None if total is None else total <= limit_ms,
                    }
                )
    return rows


def markdown_lines(
    metrics: Mapping[str, Any], profiles: Mapping[str, float] | None = None, source: str = ""
) -> list[str]:
    """The E5 report section: which limits hold, one table row per (loop, profile, limit)."""
    rows = perception_budget(metrics, profiles)
    out = [
        "Loop A (device → force) against the force-feedback limits (9 ms perceived, 16 ms "
        "hindering); loop B (operator sample → twin updated) plus each profile's added round "
        "trip against the motion-to-pixel budgets (133 / 158 / 208 ms; the display's own "
        f"latency is not included). Loops from the live loops suite{source}.",
        "",
        "| loop | profile | limit | " + " | ".join(FIGURES) + " |",
        "|---|---|---|" + "---|" * len(FIGURES),
    ]
    keyed: dict[tuple[str, str, str], dict[str, dict[str, Any]]] = {}
    for r in rows:
        keyed.setdefault((r["loop"], r["profile"], r["limit"]), {})[r["figure"]] = r
    for (loop, prof, limit), by in keyed.items():
        cells = []
        for fig in FIGURES:
            r = by[fig]
            if r["value_ms"] is None:
                cells.append("missing")
            else:
                cells.append(f"{r['value_ms']:.2f} ms {'holds' if r['holds'] else '**exceeds**'}")
        out.append(f"| {loop} | {prof} | {limit} | " + " | ".join(cells) + " |")
    measured = [r for r in rows if r["holds"] is not None]
    held = sum(bool(r["holds"]) for r in measured)
    out += [
        "",
        f"{held} of {len(measured)} measured checks hold; {len(rows) - len(measured)} "
        "figures missing from the loops result.",
        "",
    ]
    return out
