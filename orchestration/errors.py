"""Every exception robocosim raises on purpose, in one hierarchy.

``RobocosimError``
    ``InputError`` (also a ``ValueError``): bad input, named in one line; the command line exits 2
        ``UsageError``: a command-line flag or study setting
        ``FmuFileError``: a missing, unreadable or unloadable FMU file
        ``OutputError``: an output folder that cannot be used
            ``NoRoom``: less free space than an output needs
        ``FormatUnavailable``: an output format whose package is not installed
    ``OutputMoved`` (also a ``RuntimeError``): complete results kept beside their target
    ``BuildError`` (also a ``RuntimeError``): an FMU could not be built
    ``CoSimError`` (also a ``RuntimeError``): a run that stopped early, with what it recorded
    ``FmuCallError`` (also a ``RuntimeError``): an FMI call returned Discard, Error or Fatal
    ``StudyError`` (also a ``RuntimeError``): a study task's environment failed
        ``EnvironmentFailure``, ``StaleFmu``, ``WorkerDied``

The models' own errors (``plant_src.ParameterError``, ``plant_src.ReachError``) are ``ValueError``\\ s
of the model packages, which import nothing of this one; the command line treats them as bad input.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "RobocosimError",
    "InputError",
    "UsageError",
    "FmuFileError",
    "OutputError",
    "NoRoom",
    "OutputMoved",
    "FormatUnavailable",
    "BuildError",
    "CoSimError",
    "FmuCallError",
    "StudyError",
    "EnvironmentFailure",
    "StaleFmu",
    "WorkerDied",
    "STATUS_NAMES",
]

#: FMI status codes by number (fmi2Status and fmi3Status share them)
STATUS_NAMES = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class RobocosimError(Exception):
    """Base of every error robocosim raises on purpose."""


class InputError(RobocosimError, ValueError):
    """Bad input: a system, study or configuration value, named in the message."""


class UsageError(InputError):
    """Bad command-line input or study setting."""


class FmuFileError(InputError):
    """A missing or unreadable FMU file (the message names it)."""


class OutputError(InputError):
    """The output folder cannot be used (the message says why)."""


class NoRoom(OutputError):
    """Less free space than an output needs (the message names the path and both sizes)."""


class OutputMoved(RobocosimError, RuntimeError):
    """Complete results that could not be put in place (something foreign appeared at the target
    while they were computed): ``kept`` is the folder they are in."""

    def __init__(self, message: str, kept) -> None:
        super().__init__(message)
        self.kept = kept


class FormatUnavailable(InputError):
    """The chosen output format needs a package that is not installed."""


class BuildError(RobocosimError, RuntimeError):
    """An FMU could not be built (the message says which and why)."""


class CoSimError(RobocosimError, RuntimeError):
    """A run that stopped early; ``result`` holds everything recorded until then (the
    :class:`~orchestration.cosim.result.CoSimResult` of the layer above, so typed ``Any`` here)."""

    def __init__(self, message: str, result: Any) -> None:
        super().__init__(message)
        self.result = result


class FmuCallError(RobocosimError, RuntimeError):
    """An FMI call returned a status other than OK/Warning."""

    def __init__(self, instance: str, call: str, time: float | None, status: int, log: list[str]):
        self.instance, self.call, self.time, self.status, self.log = (
            instance,
            call,
            time,
            status,
            log,
        )
        when = "" if time is None else f" at t = {time!r} s"
        version = "fmi3" if call.startswith("fmi3") else "fmi2"  # the status type of the call
        last = f": {log[-1].strip().splitlines()[-1]}" if log and log[-1].strip() else ""
        super().__init__(
            f"instance '{instance}': {call}{when} returned "
            f"{version}{STATUS_NAMES.get(status, status)}{last}"
        )


class StudyError(RobocosimError, RuntimeError):
    """A study task could not be run for a reason outside its configuration."""


class EnvironmentFailure(StudyError):
    """Something outside the run's configuration went wrong (e.g. a damaged FMU copy): the task's
    result is not cached."""


class StaleFmu(StudyError):
    """This process already loaded another content under the same FMU model identifier."""


class WorkerDied(StudyError):
    """The worker process ended during a task (crash, kill, timeout)."""
