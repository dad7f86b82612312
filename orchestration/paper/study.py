"""The paper's system as a study kind (:class:`orchestration.study.kinds.StudyKind`): its FMUs,
its system, its monolithic reference, its default metric signals and bounds, and its tracking
metrics. ``robocosim study`` without ``--system`` studies this kind."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["KIND", "PAPER_METRICS", "METRIC_LABELS", "PaperKind", "tracking_metrics"]

#: the paper system's metric set: tracking signals, reference signals, power bonds (joint torque
#: times joint rate: the controller's moments act on the plant's joints)
PAPER_METRICS = {
    "kind": "paper",
    "settle_time": 3.0,
    "force": ["plant.F_n"],
    "position": ["plant.x_D", "plant.y_D", "plant.z_D"],
    "compare": [],
    "order_metric": "ref_max_force_diff",
    "power_bonds": [
        {"effort": f"plant.u{i}", "flow": f"plant.dq{i}", "displacement": f"plant.q{i}"}
        for i in (1, 2, 3)
    ],
    "plot_signals": [
        "plant.F_n",
        "controller.F_d",
        "controller.delta",
        "controller.e_x",
        "controller.e_y",
        "plant.x_D",
        "plant.y_D",
        "plant.z_D",
        "plant.z_s",
        "controller.W_tau_norm",
        "controller.W_n_norm",
        "controller.u1",
        "controller.u2",
        "controller.u3",
    ],
}

NAN = float("nan")
TRACKING_KEYS = (
    "max_force_error",
    "rms_force_error",
    "max_path_error",
    "max_delta",
    "final_W_tau_norm",
    "final_W_n_norm",
    "mean_force_in_defect",
    "force_drop_in_defect",
    "mean_delta_in_defect",
)


#: how a study report names the paper's metrics: metric -> (what, unit shown, factor from the
#: row's SI value; positions and deviations in mm)
METRIC_LABELS = {
    "ref_max_force_diff": ("max |F_n - F_n,ref|", "N", 1.0),
    "ref_rms_force_diff": ("RMS of F_n - F_n,ref", "N", 1.0),
    "ref_max_position_diff": ("max |p - p_ref|", "mm", 1e3),
    "ref_rms_position_diff": ("RMS of p - p_ref", "mm", 1e3),
    "ref_max_force_diff_window": ("max |F_n - F_n,ref| in the metrics window", "N", 1.0),
    "ref_max_position_diff_window": ("max |p - p_ref| in the metrics window", "mm", 1e3),
    "max_force_error": ("max |F_d - F_n|", "N", 1.0),
    "rms_force_error": ("RMS of F_d - F_n", "N", 1.0),
    "max_path_error": ("max tangential path error", "mm", 1e3),
    "max_delta": ("max normal deviation delta", "mm", 1e3),
    "force_drop_in_defect": ("force drop in the defect", "N", 1.0),
    "mean_delta_in_defect": ("mean delta in the defect", "mm", 1e3),
}


def tracking_metrics(signals: np.ndarray, spec) -> dict[str, float]:
    """The paper system's tracking quality (NaN for too short runs).

    Windows: t >= ``spec.settle_time`` and off the surface defect (where the cooperation law
    lowers the force on purpose; the defect has its own numbers ``force_drop_in_defect`` (N, mean
    F_d - F_n there) and ``mean_delta_in_defect`` (m)).

    Returns
    -------
    dict
        ``max_force_error``, ``rms_force_error`` (N, F_d - F_n), ``max_path_error`` (m,
        tangential), ``max_delta`` (m, normal deviation), ``final_W_tau_norm``,
        ``final_W_n_norm`` (-), ``mean_force_in_defect`` (N), ``force_drop_in_defect`` (N),
        ``mean_delta_in_defect`` (m).
    """
    if len(signals) < 2:
        return dict.fromkeys(TRACKING_KEYS, NAN)
    from orchestration.paper.metrics import scenario_metrics

    with np.errstate(all="ignore"):
        m = scenario_metrics(signals, settle_time=spec.settle_time)
    return {
        "max_force_error": m["max_abs_force_error_off_defect"],
        "rms_force_error": m["rms_force_error_off_defect"],
        "max_path_error": m["max_tangential_error"],
        "max_delta": m["max_abs_delta_off_defect"],
        "final_W_tau_norm": float(signals["controller.W_tau_norm"][-1]),
        "final_W_n_norm": float(signals["controller.W_n_norm"][-1]),
        "mean_force_in_defect": m["mean_force_in_defect"],
        "force_drop_in_defect": m["force_drop_in_defect"],
        "mean_delta_in_defect": m["mean_delta_in_defect"],
    }


def _model_overrides(params: Mapping[str, Any]) -> dict[str, Any]:
    """The swept values that are parameters of the plant or controller model."""
    from controller_src.parameters import ControllerParameters
    from plant_src import PlantParameters

    known = {"plant": PlantParameters.names(), "controller": ControllerParameters.names()}
    return {
        k: v for k, v in params.items() if k.partition(".")[2] in known.get(k.partition(".")[0], {})
    }


@dataclass(frozen=True)
class PaperKind:
    """The robot and its neural position/force controller (see the module docstring)."""

    name: str = "paper"
    ref: str = "orchestration.paper.study:KIND"
    metric_defaults: Mapping[str, Any] = field(default_factory=lambda: PAPER_METRICS)
    verdict_defaults: Mapping[str, Any] = field(
        default_factory=lambda: {"bounds": {"plant.F_n": 1000.0}}
    )
    default_reference: str = "monolithic"
    #: the tracking columns of a row (:data:`TRACKING_KEYS`), each group after a generic column
    row_columns: tuple[tuple[str, tuple[str, ...]], ...] = (
        ("fail_time", TRACKING_KEYS[:4]),
        ("ref_rms_position_diff", TRACKING_KEYS[4:6]),
        ("ref_max_output_diff", TRACKING_KEYS[6:]),
    )
    #: how a study report names and shows the metrics, and the columns of its best/worst table
    metric_labels: Mapping[str, tuple[str, str, float]] = field(
        default_factory=lambda: METRIC_LABELS
    )
    ranking_columns: tuple[str, ...] = (
        "ref_max_force_diff",
        "ref_max_position_diff",
        "max_force_error",
        "max_delta",
    )
    #: the signals a study report overlays
    report_signals: tuple[str, ...] = ("plant.F_n", "controller.delta")
    #: the report's display units over the FMUs' declared ones: positions and deviations in mm
    signal_units: Mapping[str, tuple[str, float]] = field(
        default_factory=lambda: {
            f"{inst}.{v}": ("mm", 1e3)
            for inst, names in (
                ("plant", ("x_D", "y_D", "z_D", "z_s", "penetration")),
                ("controller", ("delta", "e_x", "e_y", "x_d", "y_d", "c_n_nom")),
            )
            for v in names
        }
    )

    @property
    def report_extras(self) -> tuple:
        """The paper's sections of a study report (the cooperation-gain trade-off)."""
        from orchestration.paper.study_report import REPORT_EXTRAS

        return REPORT_EXTRAS

    def ensure_fmus(self, fmu_dir: Path, note: Callable[[str], None]) -> None:
        from orchestration.paper.fmus import ensure_fmus

        ensure_fmus(fmu_dir, note)

    def build_system(self, params: Mapping[str, Any], fmu_dir: Path, preset: str):
        from orchestration.paper.wiring import paper_system

        return paper_system(fmu_dir, preset, dict(params))

    def reference_fingerprint(self) -> dict[str, str]:
        import controller_src
        import plant_src
        from orchestration.fmi.build import package_fingerprint

        return {
            m.__name__: package_fingerprint(Path(m.__path__[0]))
            for m in (plant_src, controller_src)
        }

    def reference(
        self, params: Mapping[str, Any], preset: str, stop_time: float, interval: float, rtol: float
    ):
        from orchestration.paper.monolithic import run_monolithic
        from orchestration.paper.scenario import Scenario

        return run_monolithic(
            Scenario.paper(preset, _model_overrides(params), stop_time),
            output_interval=interval,
            rtol=rtol,
        )

    def metrics(self, signals: np.ndarray, spec) -> dict[str, float]:
        return tracking_metrics(signals, spec)


KIND = PaperKind()
