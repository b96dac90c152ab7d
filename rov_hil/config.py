"""Configuration loading: TOML files in ``config/`` → validated dataclasses.

Every value has its unit in its key or comment. Loading checks shape, finiteness and range and raises
:class:`~rov_hil.errors.ConfigError` naming the dotted field and the offending value. Nothing is read
from the environment or the home directory: a file is named explicitly, or one of the packaged
defaults is chosen by name (``bluerov2_heavy``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from rov_hil.allocation.thruster_map import ThrusterMap, load_thruster_table
from rov_hil.errors import ConfigError
from rov_hil.model import VehicleParams

DEFAULT_VEHICLE = "bluerov2_heavy"


def config_root():
    """The packaged ``config/`` folder (a Traversable; works installed or from the source tree)."""
    return resources.files("rov_hil").joinpath("configs")


def find_config(name_or_path: str | Path, kind: str) -> tuple[str, str]:
    """Resolve a packaged config name (``config/<kind>/<name>.toml``) or a file path.

    Returns
    -------
    (label, text)
        Where it came from, and its TOML text.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"{kind} config file {str(p)!r} does not exist")
        return str(p), p.read_text()
    entry = config_root().joinpath(kind, f"{name_or_path}.toml")
    if not entry.is_file():
        known = sorted(e.name[:-5] for e in config_root().joinpath(kind).iterdir() if e.name.endswith(".toml"))
        raise ConfigError(f"unknown {kind} {str(name_or_path)!r}; packaged: {', '.join(known)}")
    return f"config/{kind}/{name_or_path}.toml", entry.read_text()


def parse_toml(label: str, text: str) -> dict:
    """Parse TOML text, turning syntax errors into :class:`ConfigError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: invalid TOML ({exc})") from exc


def load_bus_table(name_or_path: str | Path) -> tuple[dict, str]:
    """The ``[bus]`` table of a bus config (``config/buses/<name>.toml`` or a file), and its label.

    Raises
    ------
    ConfigError
        The file is missing, is not TOML or has no ``[bus]`` table.
    """
    label, text = find_config(name_or_path, "buses")
    data = parse_toml(label, text)
    if not isinstance(data.get("bus"), dict):
        raise ConfigError(f"{label}: missing [bus] table")
    return data["bus"], label


# --- validated accessors --------------------------------------------------------------------
class Section:
    """A TOML table with a dotted path, for validated reads with clear errors."""

    def __init__(self, data: dict, path: str, label: str):
        if not isinstance(data, dict):
            raise ConfigError(f"{label}: [{path}] must be a table, got {type(data).__name__}")
        self.data, self.path, self.label = data, path, label

    def _where(self, key: str) -> str:
        return f"{self.label}: {self.path + '.' if self.path else ''}{key}"

    def has(self, key: str) -> bool:
        return key in self.data

    def section(self, key: str, required: bool = True) -> "Section":
        if key not in self.data:
            if required:
                raise ConfigError(f"{self._where(key)}: missing table")
            return Section({}, f"{self.path}.{key}".strip("."), self.label)
        return Section(self.data[key], f"{self.path}.{key}".strip("."), self.label)

    def raw(self, key: str, default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                raise ConfigError(f"{self._where(key)}: missing")
            return default
        return self.data[key]

    def number(self, key: str, default: float | None = None, *, lo: float | None = None, hi: float | None = None,
               strict_lo: bool = False) -> float:
        v = self.raw(key, default if default is not None else ...)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{self._where(key)}: expected a finite number, got {v!r}")
        v = float(v)
        if lo is not None and (v < lo or (strict_lo and v == lo)):
            raise ConfigError(f"{self._where(key)}: {v} must be {'>' if strict_lo else '≥'} {lo}")
        if hi is not None and v > hi:
            raise ConfigError(f"{self._where(key)}: {v} must be ≤ {hi}")
        return v

    def integer(self, key: str, default: int | None = None, *, lo: int | None = None, hi: int | None = None) -> int:
        """An integer (a TOML integer, not a float or a boolean) within [lo, hi]."""
        v = self.raw(key, default if default is not None else ...)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{self._where(key)}: expected an integer, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ConfigError(f"{self._where(key)}: {v} must be in {'' if lo is None else lo}..{'' if hi is None else hi}")
        return v

    def boolean(self, key: str, default: bool | None = None) -> bool:
        v = self.raw(key, default if default is not None else ...)
        if not isinstance(v, bool):
            raise ConfigError(f"{self._where(key)}: expected true/false, got {v!r}")
        return v

    def string(self, key: str, default: str | None = None) -> str:
        v = self.raw(key, default if default is not None else ...)
        if not isinstance(v, str):
            raise ConfigError(f"{self._where(key)}: expected a string, got {v!r}")
        return v

    def array(self, key: str, shape: tuple[int, ...], default=None, *, lo: float | None = None,
              strict_lo: bool = False) -> np.ndarray:
        v = self.raw(key, default if default is not None else ...)
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{self._where(key)}: expected numbers of shape {shape}, got {v!r}") from exc
        if a.shape != shape:
            raise ConfigError(f"{self._where(key)}: expected shape {shape}, got {a.shape} ({v!r})")
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"{self._where(key)}: non-finite value in {v!r}")
        if lo is not None:
            bad = (a <= lo) if strict_lo else (a < lo)
            if bad.any():
                raise ConfigError(f"{self._where(key)}: values must be {'>' if strict_lo else '≥'} {lo}, got {v!r}")
        return a


# --- the vehicle ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ThrusterLayout:
    """Thruster geometry and type."""

    positions: np.ndarray  # (n, 3) [m] body frame
    axes: np.ndarray  # (n, 3) [-] unit axis of positive thrust
    thrust_map: ThrusterMap
    time_constant: float  # [s] first-order lag (simulator)

    @property
    def count(self) -> int:
        return self.positions.shape[0]

    @property
    def f_max(self) -> np.ndarray:
        return np.full(self.count, self.thrust_map.max_forward)

    @property
    def f_min(self) -> np.ndarray:
        return np.full(self.count, self.thrust_map.max_reverse)


@dataclass(frozen=True)
class VehicleConfig:
    """Everything the stack knows about one vehicle: model, thrusters, allocation, control gains."""

    name: str
    source: str
    params: VehicleParams
    thrusters: ThrusterLayout
    allocation_weights: np.ndarray
    priority_groups: tuple[tuple[int, ...], ...]
    control_rate_hz: float
    raw: dict  # the parsed TOML, for sections owned by other modules (gains, arm, sensors)

    def section(self, dotted: str, required: bool = True) -> Section:
        """A validated view of one table, e.g. ``config.section("control.asmc")``."""
        s = Section(self.raw, "", self.source)
        for part in dotted.split("."):
            s = s.section(part, required=required)
        return s


def _vehicle_params(root: Section, name: str) -> VehicleParams:
    rb = root.section("rigid_body")
    am = root.section("added_mass")
    dm = root.section("damping")
    if rb.has("inertia_kg_m2"):
        inertia = rb.array("inertia_kg_m2", (3, 3))
    else:
        inertia = np.diag(rb.array("inertia_diag_kg_m2", (3,), lo=0.0, strict_lo=True))
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(0.5 * (inertia + inertia.T)) <= 0):
        raise ConfigError(f"{root.label}: rigid_body inertia must be symmetric positive definite, got {inertia.tolist()}")
    return VehicleParams(
        mass=rb.number("mass_kg", lo=0.0, strict_lo=True),
        volume=rb.number("volume_m3", lo=0.0, strict_lo=True),
        inertia=inertia,
        r_g=rb.array("r_g_m", (3,)),
        r_b=rb.array("r_b_m", (3,)),
        added_mass=am.array("diag", (6,), lo=0.0),
        linear_damping=dm.array("linear_N_s_m", (6,), lo=0.0),
        quadratic_damping=dm.array("quadratic_N_s2_m2", (6,), lo=0.0),
        rho=rb.number("water_density_kg_m3", 1000.0, lo=0.0, strict_lo=True),
        g=rb.number("gravity_m_s2", 9.81, lo=0.0, strict_lo=True),
        name=name,
    )


def _thrusters(root: Section) -> ThrusterLayout:
    th = root.section("thrusters")
    pos = np.array(th.raw("positions_m"), dtype=float) if isinstance(th.raw("positions_m"), list) else None
    if pos is None or pos.ndim != 2 or pos.shape[1] != 3:
        raise ConfigError(f"{root.label}: thrusters.positions_m must be a list of [x, y, z], got {th.raw('positions_m')!r}")
    n = pos.shape[0]
    pos = th.array("positions_m", (n, 3))
    axes = th.array("axes", (n, 3))
    norms = np.linalg.norm(axes, axis=1)
    if np.any(norms < 1e-9):
        raise ConfigError(f"{root.label}: thrusters.axes has a zero axis: {axes.tolist()}")
    axes = axes / norms[:, None]
    table = th.string("table", "t200_16v")
    p = Path(table)
    tmap = load_thruster_table(p if p.suffix == ".csv" else None, name=table if p.suffix != ".csv" else p.stem)
    scale = th.number("thrust_scale", 1.0, lo=0.0, strict_lo=True)
    if scale != 1.0:
        tmap = tmap.scaled(scale)
    return ThrusterLayout(pos, axes, tmap, th.number("time_constant_s", 0.05, lo=0.0))


def load_vehicle(name_or_path: str | Path = DEFAULT_VEHICLE) -> VehicleConfig:
    """Load and validate a vehicle config by packaged name or path.

    Raises
    ------
    ConfigError
        Naming the file, the dotted field and the offending value.
    """
    label, text = find_config(name_or_path, "vehicles")
    data = parse_toml(label, text)
    root = Section(data, "", label)
    name = root.section("vehicle").string("name")
    params = _vehicle_params(root, name)
    thr = _thrusters(root)
    al = root.section("allocation", required=False)
    weights = al.array("weights", (thr.count,), default=[1.0] * thr.count, lo=0.0, strict_lo=True)
    groups_raw = al.raw("priority_groups", [[0, 1, 2, 3, 4, 5]])
    try:
        groups = tuple(tuple(int(i) for i in g) for g in groups_raw)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{label}: allocation.priority_groups must be lists of axis indices, got {groups_raw!r}") from exc
    flat = sorted(i for g in groups for i in g)
    if flat != list(range(6)):
        raise ConfigError(f"{label}: allocation.priority_groups must cover axes 0..5 exactly once, got {groups_raw!r}")
    rate = root.section("control").number("rate_hz", 200.0, lo=1.0)
    return VehicleConfig(name, label, params, thr, weights, groups, rate, data)
