"""What the parts of the study report share: the metrics' labels and units, numbers as text,
the rows grouped by configuration, a step as text."""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from typing import Any, Iterable, Sequence

from orchestration.study.execute import ROW_KEYS

#: keys every row has (NaN or None where they do not apply): the study row's fields
REQUIRED_KEYS = ROW_KEYS


#: metric -> (what, unit shown, factor from the row's value to the unit shown) of the generic
#: metrics (the reference differences of the ``metrics.force`` and ``metrics.position`` signals,
#: in their own units); a study kind adds and relabels its own (``config["report"]["metrics"]``)
METRIC_LABELS: dict[str, tuple[str, str, float]] = {
    "ref_max_force_diff": ("max force difference to the reference", "", 1.0),
    "ref_rms_force_diff": ("RMS force difference to the reference", "", 1.0),
    "ref_max_position_diff": ("max position difference to the reference", "", 1.0),
    "ref_rms_position_diff": ("RMS position difference to the reference", "", 1.0),
    "ref_max_force_diff_window": ("max force difference in the metrics window", "", 1.0),
    "ref_max_position_diff_window": ("max position difference in the metrics window", "", 1.0),
    "coupling_defect_max": ("max coupling defect", "", 1.0),
    "coupling_energy": ("energy through the coupling", "J", 1.0),
}
#: the columns of the best/worst table besides the ranking metric, unless a study kind gives its
#: own (``config["report"]["ranking"]``)
RANKING_COLUMNS = ("ref_max_force_diff", "ref_max_position_diff")


class Labels:
    """How the report names and shows each metric: :data:`METRIC_LABELS` with those of
    ``config["report"]["metrics"]`` (a study kind's) over them."""

    def __init__(self, config: dict | None = None) -> None:
        own = ((config or {}).get("report") or {}).get("metrics") or {}
        self.table = dict(METRIC_LABELS, **{k: tuple(v) for k, v in own.items()})

    def what(self, metric: str) -> str:
        return self.table.get(metric, (metric, "", 1.0))[0]

    def unit(self, metric: str) -> str:
        return self.table.get(metric, (metric, "", 1.0))[1]

    def label(self, metric: str) -> str:
        """ "what [unit]" (without a unit: what)."""
        unit = self.unit(metric)
        return f"{self.what(metric)} [{unit}]" if unit else self.what(metric)

    def shown(self, metric: str, value: Any) -> float:
        """A row's value of ``metric`` in the unit the report shows."""
        return _num(value) * self.table.get(metric, (metric, "", 1.0))[2]


def ranking_columns(config: dict) -> tuple[str, ...]:
    """The extra columns of the best/worst table (:data:`RANKING_COLUMNS` or the kind's)."""
    own = ((config or {}).get("report") or {}).get("ranking")
    return tuple(own) if own is not None else RANKING_COLUMNS


_PREFERRED_ERRORS = (
    "ref_max_force_diff",
    "ref_max_force_diff_window",  # after the start-up transient
    "ref_rms_force_diff",
    "ref_max_position_diff",
    "ref_rms_position_diff",
)


_SCHEME_ORDER = {"gauss-seidel": 0, "jacobi": 1}


_STATUS_STYLE = {
    "stable": ("o", "tab:green"),
    "diverged": ("x", "tab:red"),
    "failed": ("s", "black"),
}


def _num(value: Any) -> float:
    """A float, NaN for None and anything not a number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v


def _finite(value: Any) -> bool:
    return math.isfinite(_num(value))


def format_value(value: Any, digits: int = 3) -> str:
    """``digits`` significant digits ("0.0402", "1.5e-05"); "n/a" for None, NaN and non-numbers."""
    v = _num(value)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return f"{v:.{digits}g}"


def _cell(text: Any, width: int = 160) -> str:
    s = " ".join(str(text).split()).replace("|", "\\|")
    return s if len(s) <= width else s[: width - 1] + "…"


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return out


def _varying_params(rows: list[dict], config: dict) -> list[str]:
    names = list((config.get("params") or {}).keys())
    values: dict[str, set] = {}
    for r in rows:
        for k, v in (r.get("params") or {}).items():
            values.setdefault(k, set()).add(json.dumps(v, sort_keys=True, default=str))
    names += [k for k, vs in values.items() if len(vs) > 1 and k not in names]
    return [n for n in names if n in values]


def _hashable(value: Any) -> Any:
    try:
        hash(value)
        return value
    except TypeError:
        return json.dumps(value, sort_keys=True, default=str)


def _param_text(value: Any) -> str:
    return format_value(value, 4) if _finite(value) else str(value)


def _key(row: dict, varying: list[str]) -> tuple:
    params = row.get("params") or {}
    k = row.get("extrapolation")
    return (
        str(row.get("scheme")),
        int(k) if k is not None and _finite(k) else -1,
        tuple((n, _hashable(params.get(n))) for n in varying),
    )


def _key_label(key: tuple) -> str:
    scheme, k, params = key
    text = f"{scheme} k={k}" if k >= 0 else str(scheme)
    if params:
        text += ", " + ", ".join(f"{n.split('.')[-1]}={_param_text(v)}" for n, v in params)
    return text


def _groups(rows: list[dict], varying: list[str]) -> "OrderedDict[tuple, list[dict]]":
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_key(r, varying), []).append(r)

    def order(key):
        scheme, k, params = key
        return (
            _SCHEME_ORDER.get(scheme, 9),
            scheme,
            k,
            tuple((_num(v), "") if _finite(v) else (math.inf, str(v)) for _, v in params),
        )

    return OrderedDict(
        (k, sorted(groups[k], key=lambda r: _num(r.get("step")))) for k in sorted(groups, key=order)
    )


def _stable(row: dict) -> bool:
    return row.get("status") == "stable"


def _step_of(row: dict) -> str:
    """A run's step as the command line prints it (orchestration.cosim.grid.step_text)."""
    from orchestration.cosim.grid import step_text

    exact = row.get("step_exact")
    if exact:
        return step_text(exact)
    return _h(row.get("step"))


def _h(step: Any) -> str:
    """A step (s) as the command line prints it; the report's 4 digits where it is no step."""
    from orchestration.cosim.grid import step_text

    if not _finite(step) or _num(step) <= 0:
        return format_value(step, 4)
    return step_text(_num(step))


def run_name(row: dict) -> str:
    """A run named by what it is: step, scheme, extrapolation order and its swept parameters
    (``H = 0.001 s, gauss-seidel, k = 0, w_delta = 5000``)."""
    label = f"H = {_step_of(row)} s, {row.get('scheme', '?')}"
    if _finite(row.get("extrapolation")):
        label += f", k = {int(_num(row['extrapolation']))}"
    params = row.get("params") or {}
    label += "".join(f", {n.split('.')[-1]} = {_param_text(v)}" for n, v in params.items())
    return label
