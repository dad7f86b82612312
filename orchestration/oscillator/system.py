"""The analytical test system of stability studies: a mass and a spring-damper in two FMUs.

``MassBody`` (m x'' = F, integrated exactly over a step for a held or polynomial force; outputs x,
v; no direct feedthrough) and ``SpringDamper`` (F = -(k x + c v) from its inputs x, v; direct
feedthrough) form a damped oscillator closed through the master:

    omega = sqrt(k/m),    zeta = c / (2 sqrt(k m)),    mu = omega H.

Coupled explicitly (docs/cosimulation.md 2.2), the loop is stable for

* Gauss-Seidel (mass, then spring; the mass gets F_n = F(x_n, v_n)): the one-step map has
  det = 1 - 2 zeta mu + mu^2/2, so H < 2 c/k exactly in the underdamped range, whatever m;
* Jacobi (the mass gets F_{n-1}: one step of extra lag under FMI 2.0): H < mu* / omega with
  mu* ~ (4/3) zeta, i.e. H ~ (2/3) c/k (mu*/zeta = 1.3175 at zeta = 0.1).

:func:`theoretical_limit` computes the exact limits from the spectral radius of the one-step map
(also with linear or quadratic input extrapolation); :func:`limit_formula` gives the
closed forms. Measured with :func:`orchestration.study.stability.stability_limit` through the FMUs
(m = 1 kg, k = 100 N/m, x0 = 0.1 m, 0-20 s; bisection over N = 20 s / H to 1 %; verdict: the
amplitude of x and v in the last quarter of the run against the first; bracket [largest stable,
smallest unstable], estimate = its midpoint):

    zeta  scheme        k  bracket [s]            exact [s]  estimate  formula [s]         estimate
                                                              vs exact                      vs formula
    0.1   Gauss-Seidel  0  0.040000 .. 0.040323   0.040000   +0.40 %   2c/k     = 0.04000  +0.40 %
    0.1   Jacobi        0  0.013123 .. 0.013201   0.013175   -0.10 %   (2/3)c/k = 0.01333  -1.28 %
    0.1   Gauss-Seidel  1  0.090090 .. 0.090909   0.090273   +0.25 %
    0.1   Jacobi        1  0.019417 .. 0.019589   0.019485   +0.09 %
    0.05  Gauss-Seidel  0  0.019920 .. 0.020101   0.020000   +0.05 %   0.02000             +0.05 %
    0.05  Jacobi        0  0.006614 .. 0.006669   0.006647   -0.08 %   0.006667            -0.38 %

(first two rows: tests/test_stability.py, range 0.005-0.08 s; the others:
``benchmarks/stability_limits.py``, range theory/4 .. 2 theory; 10-11 runs of 0.05-0.3 s each per
limit). Linear extrapolation of the force *widens* the stable range of this loop (2.3 times for
Gauss-Seidel, 1.5 times for Jacobi): the master's warning that extrapolation in a feedthrough loop
can destabilise it is a caution, not a rule. With k = 0 the Gauss-Seidel limit sits exactly on the
boundary (|eigenvalue| = 1 at H = 2c/k, a neutral oscillation that the verdict counts as stable).

The FMU scripts live in ``oscillator_fmus/`` (unique module names ``MassBody`` and
``SpringDamper``: pythonfmu's own binary imports an FMU's script by its file name into the host's
interpreter, where a second FMU whose script has the same name fails to instantiate).
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from orchestration.errors import InputError
from orchestration.fmi.build import (
    UNIT_BASE,
    complete_description,
    pythonfmu_build,
    read_raw_fmu,
    write_fmu,
)
from orchestration.system.model import Connection, Instance, System

__all__ = [
    "FMU_SCRIPTS",
    "OSCILLATOR_SIGNALS",
    "build_oscillator_fmus",
    "oscillator_system",
    "write_oscillator_system",
    "one_step_matrix",
    "spectral_radius",
    "theoretical_limit",
    "limit_formula",
    "oscillator_recurrence",
    "damping_ratio",
]

FMU_DIR = Path(__file__).resolve().parent / "fmus"
#: script of each FMU; its outputs depend on its inputs (direct feedthrough) or not
FMU_SCRIPTS: dict[str, tuple[Path, bool]] = {
    "MassBody": (FMU_DIR / "MassBody.py", False),
    "SpringDamper": (FMU_DIR / "SpringDamper.py", True),
}
#: the recorded outputs a stability verdict of the oscillator looks at
OSCILLATOR_SIGNALS = ("mass.x", "mass.v")

_UNITS = {
    "MassBody": {
        "m": "kg",
        "x0": "m",
        "v0": "m/s",
        "F": "N",
        "dF": "N/s",
        "ddF": "N/s2",
        "x": "m",
        "v": "m/s",
    },
    "SpringDamper": {"k": "N/m", "c": "N.s/m", "x": "m", "v": "m/s", "F": "N"},
}
_UNIT_BASE = {**UNIT_BASE, "N.s/m": {"kg": 1, "s": -1}, "N/s2": {"kg": 1, "m": 1, "s": -4}}
_BUILD_INFO = "oscillator_build.json"


def _script_hash(script: Path) -> str:
    return hashlib.sha256(script.read_bytes()).hexdigest()


def _complete(raw: Path, dest: Path, name: str, feedthrough: bool, script_hash: str) -> Path:
    """Units, output dependencies, initial unknowns, input-rate ports, a content GUID, fixed bytes."""
    entries = read_raw_fmu(raw)
    xml = entries.pop("modelDescription.xml")
    units = _UNITS[name]
    # an input d<x> is the derivative of the input <x> (input-rate ports)
    derivatives = {v: v[1:] for v in units if v.startswith("d") and v[1:] in units}
    md = complete_description(
        xml, name, units, feedthrough, derivatives=derivatives, unit_base=_UNIT_BASE
    )
    entries[f"resources/{_BUILD_INFO}"] = json.dumps({"script_sha256": script_hash}).encode()
    return write_fmu(dest, entries, md)


def _up_to_date(path: Path, script_hash: str) -> bool:
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read(f"resources/{_BUILD_INFO}"))["script_sha256"] == script_hash
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return False


def build_oscillator_fmus(dest_dir: str | Path, force: bool = False) -> dict[str, Path]:
    """Build ``MassBody.fmu`` and ``SpringDamper.fmu`` into ``dest_dir`` (skipped for an FMU that
    is already built from the same script unless ``force``).

    Parameters
    ----------
    dest_dir : str or Path
        Output folder (created).
    force : bool
        Rebuild even if up to date (default False).

    Returns
    -------
    dict
        {"MassBody": path, "SpringDamper": path}. Identical scripts give identical bytes (the GUID is
        derived from the content), so a study cache keyed on the FMUs' content stays valid.
    """
    out = Path(dest_dir)
    out.mkdir(parents=True, exist_ok=True)
    built = {}
    for name, (script, feedthrough) in FMU_SCRIPTS.items():
        dest = out / f"{name}.fmu"
        h = _script_hash(script)
        if force or not _up_to_date(dest, h):
            with tempfile.TemporaryDirectory(prefix="robocosim_osc_") as tmp:
                # pythonfmu's build only: write_fmu compiles the binary once, with the units in
                raw = pythonfmu_build(script, dest_dir=Path(tmp))
                _complete(raw, dest, name, feedthrough, h)
        built[name] = dest
    return built


def damping_ratio(m: float, k: float, c: float) -> float:
    """zeta = c / (2 sqrt(k m)) (m in kg, k in N/m, c in N s/m)."""
    return c / (2.0 * math.sqrt(k * m))


def _check_physical(m: float, k: float, c: float) -> None:
    for name, value in (("m", m), ("k", k)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"oscillator parameter {name} = {value!r} must be finite and > 0")
    if not (math.isfinite(c) and c >= 0):
        raise InputError(f"oscillator parameter c = {c!r} must be finite and >= 0")


def oscillator_system(
    fmu_dir: str | Path,
    m: float = 1.0,
    k: float = 100.0,
    c: float = 2.0,
    x0: float = 0.1,
    v0: float = 0.0,
    stop_time: float | None = 20.0,
    build: bool = True,
) -> System:
    """The oscillator as a :class:`~orchestration.system.model.System` (instances ``mass``, ``spring``).

    Parameters
    ----------
    fmu_dir : str or Path
        Folder of ``MassBody.fmu`` and ``SpringDamper.fmu`` (built there if ``build`` and missing or
        stale).
    m : float
        Mass, kg (default 1).
    k : float
        Spring stiffness, N/m (default 100).
    c : float
        Damping coefficient, N s/m (default 2: zeta = 0.1 with the defaults).
    x0, v0 : float
        Initial position, m (default 0.1), and velocity, m/s (default 0).
    stop_time : float or None
        End time, s (default 20 s, about 32 periods; None: the FMUs' default experiment, also 20 s).
    build : bool
        Build the FMUs if needed (default True).

    Returns
    -------
    System
        Connections mass.x -> spring.x, mass.v -> spring.v, spring.F -> mass.F (the mass's rate
        ports dF, ddF take the master's extrapolation slopes, ``extrapolation`` 1 or 2).
    """
    _check_physical(m, k, c)
    d = Path(fmu_dir)
    if build:
        paths = build_oscillator_fmus(d)
    else:
        paths = {n: d / f"{n}.fmu" for n in FMU_SCRIPTS}
    return System(
        [
            Instance("mass", paths["MassBody"], {"m": float(m), "x0": float(x0), "v0": float(v0)}),
            Instance("spring", paths["SpringDamper"], {"k": float(k), "c": float(c)}),
        ],
        [
            Connection("mass.x", "spring.x"),
            Connection("mass.v", "spring.v"),
            Connection("spring.F", "mass.F"),
        ],
        stop_time,
    )


def write_oscillator_system(
    directory: str | Path,
    m: float = 1.0,
    k: float = 100.0,
    c: float = 2.0,
    x0: float = 0.1,
    v0: float = 0.0,
    stop_time: float = 20.0,
) -> Path:
    """Build the FMUs into ``directory`` and write ``oscillator.toml`` next to them (a system file
    for ``robocosim run --system`` or a study); parameters as in :func:`oscillator_system`.
    Returns the file's path."""
    _check_physical(m, k, c)
    d = Path(directory)
    build_oscillator_fmus(d)
    text = (
        f"# damped oscillator: omega = {math.sqrt(k / m):.6g} rad/s, zeta = "
        f"{damping_ratio(m, k, c):.6g}; orchestration.oscillator.system\n"
        f"stop_time = {float(stop_time)!r}\n\n"
        f'[[instances]]\nname = "mass"\nfmu = "MassBody.fmu"\n'
        f"[instances.parameters]\nm = {float(m)!r}\nx0 = {float(x0)!r}\nv0 = {float(v0)!r}\n\n"
        f'[[instances]]\nname = "spring"\nfmu = "SpringDamper.fmu"\n'
        f"[instances.parameters]\nk = {float(k)!r}\nc = {float(c)!r}\n\n"
        '[[connections]]\nfrom = "mass.x"\nto = "spring.x"\n\n'
        '[[connections]]\nfrom = "mass.v"\nto = "spring.v"\n\n'
        '[[connections]]\nfrom = "spring.F"\nto = "mass.F"\n'
    )
    path = d / "oscillator.toml"
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------ theory


def _scheme_name(scheme) -> str:
    value = getattr(scheme, "value", scheme)
    if value not in ("jacobi", "gauss-seidel"):
        raise InputError(f"unknown coupling scheme {scheme!r} (use jacobi or gauss-seidel)")
    return value


def _extrapolated(u: list[float], h: float, order: int) -> tuple[float, float, float]:
    """(value, slope, curvature) the master sends from the transferred values u (newest last)."""
    u0 = u[-1]
    if order == 0 or len(u) == 1:
        return u0, 0.0, 0.0
    if order == 1 or len(u) == 2:
        return u0, (u0 - u[-2]) / h, 0.0
    return u0, (3.0 * u0 - 4.0 * u[-2] + u[-3]) / (2.0 * h), (u0 - 2.0 * u[-2] + u[-3]) / (h * h)


def _mass_step(x: float, v: float, f: tuple[float, float, float], h: float, m: float):
    a, da, dda = f[0] / m, f[1] / m, f[2] / m
    return (
        x + v * h + h * h * (0.5 * a + h * (da / 6.0 + h * dda / 24.0)),
        v + h * (a + h * (0.5 * da + h * dda / 6.0)),
    )


def oscillator_recurrence(
    scheme,
    step: float,
    n_steps: int,
    m: float = 1.0,
    k: float = 100.0,
    c: float = 2.0,
    x0: float = 0.1,
    v0: float = 0.0,
    extrapolation: int = 0,
) -> np.ndarray:
    """What the master computes for the oscillator, as a plain recurrence (start-up included).

    Gauss-Seidel transfers u_n = F_n = -(k x_n + c v_n) to the mass at step n, Jacobi u_n = F_{n-1}
    (u_0 = F_0, from the initialization exchange); with ``extrapolation`` 1 or 2 the mass gets the
    slopes of the polynomial through the last transferred values (lower order while the history is
    short), as :func:`orchestration.cosim.master.cosimulate` does.

    Parameters
    ----------
    scheme : "jacobi" | "gauss-seidel" or Scheme
    step : float
        Communication step H, s (constant).
    n_steps : int
        Number of steps.
    m, k, c, x0, v0 : float
        As in :func:`oscillator_system` (kg, N/m, N s/m, m, m/s).
    extrapolation : int
        0 hold (default), 1 linear, 2 quadratic.

    Returns
    -------
    ndarray, shape (n_steps + 1, 2)
        x (m) and v (m/s) at t = n H.
    """
    sch = _scheme_name(scheme)
    out = np.empty((n_steps + 1, 2))
    x, v = float(x0), float(v0)
    out[0] = x, v
    forces = [-(k * x + c * v)]  # F_j, j = 0..n
    sent: list[float] = []
    for n in range(n_steps):
        sent.append(forces[n] if sch == "gauss-seidel" else forces[max(n - 1, 0)])
        x, v = _mass_step(x, v, _extrapolated(sent[-3:], step, extrapolation), step, m)
        forces.append(-(k * x + c * v))
        out[n + 1] = x, v
    return out


def one_step_matrix(
    scheme, step: float, m: float = 1.0, k: float = 100.0, c: float = 2.0, extrapolation: int = 0
) -> np.ndarray:
    """The linear map of the co-simulated oscillator over one communication step (after start-up).

    State z_n = (x_n, v_n, x_{n-1}, v_{n-1}, x_{n-2}, v_{n-2}, x_{n-3}, v_{n-3}); the transferred
    force is u_n = F_n (Gauss-Seidel) or F_{n-1} (Jacobi) with F_j = -(k x_j + c v_j), and the mass
    integrates exactly under the polynomial through the last ``extrapolation`` + 1 values of u. The
    loop is asymptotically stable iff the spectral radius is < 1.

    Parameters
    ----------
    scheme : "jacobi" | "gauss-seidel" or Scheme
    step : float
        H, s.
    m, k, c : float
        kg, N/m, N s/m (defaults 1, 100, 2).
    extrapolation : int
        0, 1 or 2.

    Returns
    -------
    ndarray, shape (8, 8)
    """
    sch = _scheme_name(scheme)
    lag = 0 if sch == "gauss-seidel" else 1

    def advance(z):
        xs, vs = z[0::2], z[1::2]  # newest first
        forces = [-(k * xs[j] + c * vs[j]) for j in range(4)]
        sent = [forces[j + lag] for j in range(extrapolation, -1, -1)]  # oldest first
        x, v = _mass_step(xs[0], vs[0], _extrapolated(sent, step, extrapolation), step, m)
        return np.array([x, v, *z[:6]])

    return np.column_stack([advance(e) for e in np.eye(8)])


def spectral_radius(
    scheme, step: float, m: float = 1.0, k: float = 100.0, c: float = 2.0, extrapolation: int = 0
) -> float:
    """Largest |eigenvalue| of :func:`one_step_matrix` (< 1: stable)."""
    return float(max(abs(np.linalg.eigvals(one_step_matrix(scheme, step, m, k, c, extrapolation)))))


def theoretical_limit(
    scheme,
    m: float = 1.0,
    k: float = 100.0,
    c: float = 2.0,
    extrapolation: int = 0,
    rel_tol: float = 1e-10,
) -> float:
    """The largest stable communication step H*, s: the first H at which the spectral radius of the
    one-step map reaches 1 (scanned on a geometric grid from 1e-4/omega to 20/omega, then bisected
    to ``rel_tol``). 0.0 if no step is stable (c = 0: an undamped spring is unstable for every H);
    inf if every step up to 20/omega is stable.

    Parameters
    ----------
    scheme : "jacobi" | "gauss-seidel" or Scheme
    m, k, c : float
        kg, N/m, N s/m (defaults 1, 100, 2).
    extrapolation : int
        0, 1 or 2 (default 0).
    rel_tol : float
        Relative width of the final bracket (default 1e-10).

    Examples
    --------
    m = 1, k = 100, c = 2 (zeta = 0.1): Gauss-Seidel 0.04 s (= 2c/k), Jacobi 0.0131753 s
    (mu*/zeta = 1.3175; the formula (2/3)c/k gives 0.01333 s).
    """
    _check_physical(m, k, c)
    omega = math.sqrt(k / m)
    grid = np.geomspace(1e-4 / omega, 20.0 / omega, 1200)
    prev = None
    for h in grid:
        if spectral_radius(scheme, h, m, k, c, extrapolation) >= 1.0:
            if prev is None:
                return 0.0
            lo, hi = prev, float(h)
            while hi - lo > rel_tol * lo:
                mid = 0.5 * (lo + hi)
                if spectral_radius(scheme, mid, m, k, c, extrapolation) < 1.0:
                    lo = mid
                else:
                    hi = mid
            return lo
        prev = float(h)
    return math.inf


def limit_formula(scheme, k: float = 100.0, c: float = 2.0) -> float:
    """The closed forms of docs/cosimulation.md 2.2, s: Gauss-Seidel 2c/k, Jacobi (2/3)c/k (k in
    N/m, c in N s/m; zero-order hold, light damping)."""
    return (2.0 if _scheme_name(scheme) == "gauss-seidel" else 2.0 / 3.0) * c / k
