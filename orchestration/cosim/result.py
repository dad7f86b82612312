"""What a co-simulation returns: the recorded signals and the run's metadata."""

from __future__ import annotations

import platform
from dataclasses import dataclass, field

import numpy as np


@dataclass
class CoSimResult:
    """Recorded signals (structured array, ``time`` first) and metadata."""

    signals: np.ndarray
    metadata: dict = field(default_factory=dict)
    error: str | None = None

    def to_pandas(self):
        """The signals as a pandas DataFrame indexed by ``time`` (s), one column per recorded
        ``<instance>.<variable>``, the values bit for bit those of :attr:`signals`, and
        :attr:`metadata` in ``DataFrame.attrs``. Needs pandas (``pip install pandas``)."""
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


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import fmpy

    from orchestration import __version__

    try:  # from the metadata: importing pythonfmu would cost more than the run of a short system
        pythonfmu = version("pythonfmu")
    except PackageNotFoundError:
        pythonfmu = "not installed"
    return {
        "robocosim": __version__,
        "fmpy": fmpy.__version__,
        "pythonfmu": pythonfmu,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
