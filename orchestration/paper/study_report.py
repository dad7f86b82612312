"""The paper system's own part of a study report: the cooperation-gain trade-off.

For a sweep of ``controller.w_delta`` the force drop in the surface defect (F_d - F_n there)
against the mean path deviation delta there, one curve per step: the paper's trade-off between
force tracking and path tracking (analytically Ke h w/(Ke + w) and Ke h/(Ke + w)). The paper's
study kind hands :data:`REPORT_EXTRAS` to :func:`orchestration.study.report.write_report`.
"""

from __future__ import annotations

from orchestration.study.report import Tradeoff, TradeoffAxis

__all__ = ["W_DELTA_TRADEOFF", "REPORT_EXTRAS"]

W_DELTA_TRADEOFF = Tradeoff(
    parameter="controller.w_delta",
    unit="N/m",
    title="Cooperation gain",
    x=TradeoffAxis(
        "mean_delta_in_defect",
        short="mean delta",
        text="mean deviation",
        axis="mean path deviation delta in the defect",
        unit="mm",
        scale=1e3,
    ),
    y=TradeoffAxis(
        "force_drop_in_defect",
        short="force drop",
        text="force drop in the defect",
        axis="force drop F_d - F_n in the defect",
        unit="N",
    ),
    where=" in the defect",
    plot_title="cooperation gain: force against path in the defect",
)

#: the paper's extras of the study report
REPORT_EXTRAS = (W_DELTA_TRADEOFF,)
