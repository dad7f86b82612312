"""What a co-simulation returns: the recorded signals and the run's metadata.

The master fills a typed :class:`RunMetadata`; :attr:`CoSimResult.metadata` is the plain dict its
:meth:`RunMetadata.to_dict` makes (what ``metadata.json`` holds, every key in the order it is
written), so ``result.metadata["key"]``, ``dict(result.metadata, ...)`` and ``json.dumps`` keep
working; :attr:`CoSimResult.run` is the typed object it was made from (``None`` for a result built
by hand)."""

from __future__ import annotations

import platform
from dataclasses import dataclass, field, fields

import numpy as np


@dataclass
class FixedStepInfo:
    """What only a fixed-step run records."""

    step_s: float
    initial_exchange: bool
    base_steps: int
    decimation: int
    rates: dict[str, int]


@dataclass
class RunStats:
    """What the run measured and how it ended (``error`` None: it reached the stop time)."""

    wall_time_s: float  # all of it: open, initialize, step, close
    stepping_wall_time_s: float  # the loop over the steps alone
    do_step_calls: dict[str, int]
    rows: int
    real_time_factor: float | None
    error: str | None


@dataclass
class AdaptiveStats:
    """The step-size control of an adaptive run: counts, settings, accepted steps, every trial."""

    trials: int = 0
    accepted: int = 0
    rejected: int = 0
    rollbacks: int = 0
    rtol: float = 0.0
    atol: float = 0.0
    min_step: str = ""
    max_step: str = ""
    error_signals: list[str] = field(default_factory=list)
    safety: float = 0.9
    min_factor: float = 0.2
    max_factor: float = 2.0
    smallest_accepted_step_s: float | None = None
    largest_accepted_step_s: float | None = None
    log: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: the keys of metadata.json in the order they are written, per kind of run
FIXED_KEYS = (
    "system step step_s initial_exchange extrapolation warnings scheme order start_time_s "
    "stop_time_s base_steps decimation rates guids compiled inputs_at_start_value column_types "
    "units versions "
    "interrupted wall_time_s stepping_wall_time_s do_step_calls rows real_time_factor error "
    "recording"
).split()
ADAPTIVE_KEYS = (
    "system step scheme order start_time_s stop_time_s guids compiled versions "
    "inputs_at_start_value column_types units extrapolation warnings interrupted wall_time_s "
    "stepping_wall_time_s "
    "do_step_calls rows error real_time_factor adaptive"
).split()


@dataclass
class RunMetadata:
    """The metadata of one run. Set before it starts: the description; ``fixed`` (fixed step) or
    ``adaptive`` (step doubling). Set when it ends: ``stats``, ``recording`` (fixed step), and
    ``interrupted`` (reason, time_s, signal) if a run control stopped it."""

    system: dict
    step: str
    scheme: str
    order: list[str]
    start_time_s: float
    stop_time_s: float
    guids: dict[str, str]
    versions: dict[str, str]
    inputs_at_start_value: list
    column_types: dict[str, str]
    extrapolation: dict[str, int]
    warnings: list[str]
    units: dict[str, str] | None = None  # column -> the unit its FMU declares (time: s)
    fixed: FixedStepInfo | None = None
    adaptive: AdaptiveStats | None = None
    interrupted: dict | None = None
    stats: RunStats | None = None
    recording: str | None = None
    #: per instance: runs compiled models (True), carries them but runs its plain Python
    #: (False), carries none (None); set once the instances are open
    compiled: dict[str, bool | None] | None = None

    def to_dict(self) -> dict:
        """The plain dict written to ``metadata.json`` (keys not yet set are left out)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for part in (self.fixed, self.stats):
            if part is not None:
                values.update({f.name: getattr(part, f.name) for f in fields(part)})
        if self.adaptive is not None:
            values["adaptive"] = self.adaptive.to_dict() if self.stats is not None else None
        keys = FIXED_KEYS if self.fixed is not None else ADAPTIVE_KEYS
        return {k: values[k] for k in keys if values.get(k, None) is not None or _set(self, k)}

    def __getitem__(self, key: str):
        return self.to_dict()[key]


def _set(meta: RunMetadata, key: str) -> bool:
    """Whether ``key`` (None at the moment) is part of the metadata yet."""
    return meta.stats is not None and key in ("real_time_factor", "error")


@dataclass
class CoSimResult:
    """Recorded signals (structured array, ``time`` first), metadata (a dict, see the module
    docstring), the error that ended the run early (None if it reached the stop time) and the
    typed metadata."""

    signals: np.ndarray
    metadata: dict = field(default_factory=dict)
    error: str | None = None
    run: RunMetadata | None = field(default=None, repr=False, compare=False)

    def to_pandas(self):
        """The signals as a pandas DataFrame indexed by ``time`` (s), one column per recorded
        ``<instance>.<variable>``, the values bit for bit those of :attr:`signals`, and
        :attr:`metadata` in ``DataFrame.attrs`` (``attrs["units"]``: column -> unit, the index's
        too). Needs pandas (``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                "CoSimResult.to_pandas needs pandas, which is not installed: pip install pandas"
            ) from None
        names = self.signals.dtype.names
        frame = pd.DataFrame(
            {name: np.asarray(self.signals[name]) for name in names[1:]},
            index=pd.Index(np.asarray(self.signals[names[0]]), name=names[0]),
        )
        frame.attrs.update(self.metadata)
        return frame

    to_dataframe = to_pandas


def versions() -> dict[str, str]:
    """The versions of robocosim and of what a run depends on."""
    import fmpy

    from orchestration import __version__, installed_version

    # from the metadata: importing pythonfmu would cost more than the run of a short system
    pythonfmu = installed_version("pythonfmu") or "not installed"
    return {
        "robocosim": __version__,
        "fmpy": fmpy.__version__,
        "pythonfmu": pythonfmu,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def column_units(resolved, columns) -> dict[str, str]:
    """The unit of each column ``<instance>.<variable>`` of ``resolved`` (a ResolvedSystem) whose
    variable declares one; ``time`` is in s."""
    units = {"time": "s"}
    for column in columns:
        inst, _, var = column.partition(".")
        info = resolved.infos.get(inst)
        v = info.variables.get(var) if info is not None else None
        if v is not None and v.unit:
            units[column] = v.unit
    return units
