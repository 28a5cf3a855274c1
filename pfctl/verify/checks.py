"""The result type of a verification check and the table that shows them."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

PASS, BOUNDED, FAIL = "pass", "bounded", "fail"


@dataclass(frozen=True)
class Check:
    """One verified claim: ``status`` is pass, bounded or fail.

    ``margin`` is the worst normalized margin (positive: the claim holds there), ``where``
    says where it occurred, ``detail`` carries numbers worth reporting.
    """

    name: str
    status: str
    margin: float | None
    where: str
    summary: str
    detail: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def overall(checks: list[Check]) -> str:
    if any(c.status == FAIL for c in checks):
        return FAIL
    if any(c.status == BOUNDED for c in checks):
        return BOUNDED
    return PASS


def table(checks: list[Check]) -> str:
    """A plain-text table: name, status, worst margin, where, summary."""
    rows = [("check", "status", "worst margin", "where", "summary")]
    for c in checks:
        m = "-" if c.margin is None else f"{c.margin:.3e}"
        rows.append((c.name, c.status, m, c.where, c.summary))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = []
    for j, r in enumerate(rows):
        lines.append("  ".join(r[i].ljust(widths[i]) for i in range(4)) + "  " + r[4])
        if j == 0:
            lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 7)
    return "\n".join(lines)
