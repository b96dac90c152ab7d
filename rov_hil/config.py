"""Configuration loading: TOML files in ``config/`` → validated dataclasses.

Every value has its unit in its key or comment. Loading checks shape, finiteness and range and raises
:class:`~rov_hil.errors.ConfigError` naming the dotted field and the offending value. Nothing is read
from the environment or the home directory: a file is named explicitly, or one of the packaged
defaults is chosen by name (``bluerov2_heavy``).
"""

from __future__ import annotations

import difflib
import math
import re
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
_PACKAGED_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")  # no separators, no "..": stays in config/<kind>/

#: Tables of a vehicle file; each is read (and its keys checked) by the module that owns it.
VEHICLE_TABLES = {"vehicle", "rigid_body", "added_mass", "damping", "thrusters", "allocation", "control", "arm",
                  "estimator", "sensors"}

#: Orders of magnitude a vehicle's physical values must lie within: from a hand-sized test vehicle to a
#: work-class ROV, with margin. A value outside is a typo or a unit error (grams for kilograms), and
#: running on it ends in NaN, not in a result. Inertia and added mass are bounded relative to the mass.
LIMITS = {
    "mass_kg": (0.1, 1e5),
    "buoyancy_ratio": (0.5, 2.0),  # [-] ρ V / m
    "radius_of_gyration_m": (0.01, 10.0),  # √(I_ii / m)
    "added_mass_ratio": (0.0, 10.0),  # [-] added mass / mass, added inertia / largest inertia
    "linear_damping": (0.0, 1e6),  # [N·s/m], [N·m·s/rad]
    "quadratic_damping": (0.0, 1e6),  # [N·s²/m²], [N·m·s²/rad²]
    "offset_m": (-10.0, 10.0),  # r_g, r_b, thruster positions
    "water_density_kg_m3": (900.0, 1100.0),
    "gravity_m_s2": (9.0, 10.5),
    "thrust_n": (0.01, 1e5),  # largest forward and reverse thrust of one thruster
    "thrust_scale": (0.01, 100.0),
    "time_constant_s": (0.0, 5.0),
    "rate_hz": (1.0, 10_000.0),  # as the command line's --rate
}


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
        try:
            return str(p), p.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{kind} config file {str(p)!r} cannot be read ({exc})") from exc
    if not _PACKAGED_NAME.fullmatch(str(name_or_path)):
        raise ConfigError(f"{kind} {str(name_or_path)!r}: a packaged config is named by a plain name "
                          "(letters, digits, _ . -); a file of your own ends in .toml")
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
        self.asked: set[str] = set()  # every key a reader asked for (read, tested or defaulted)

    def _where(self, key: str) -> str:
        return f"{self.label}: {self.path + '.' if self.path else ''}{key}"

    def check_keys(self, known=None) -> "Section":
        """Refuse keys this table does not know, naming the closest known one.

        ``known`` defaults to the keys asked for so far, so a reader that reads its table and then
        calls this needs no second list of its keys. A misspelt key must not fall back to a default
        silently (``mas_kg`` for ``mass_kg``).
        """
        known = set(self.asked if known is None else known)
        unknown = sorted(set(self.data) - known)
        if not unknown:
            return self
        hints = []
        for k in unknown:
            close = difflib.get_close_matches(k, sorted(known), n=1, cutoff=0.6)
            hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        where = f"[{self.path}]" if self.path else "top level"
        raise ConfigError(f"{self.label}: {where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(hints)}; "
                          f"known: {', '.join(sorted(known)) or 'none'}")

    def has(self, key: str) -> bool:
        self.asked.add(key)
        return key in self.data

    def section(self, key: str, required: bool = True) -> "Section":
        self.asked.add(key)
        if key not in self.data:
            if required:
                raise ConfigError(f"{self._where(key)}: missing table")
            return Section({}, f"{self.path}.{key}".strip("."), self.label)
        return Section(self.data[key], f"{self.path}.{key}".strip("."), self.label)

    def raw(self, key: str, default: Any = ...) -> Any:
        self.asked.add(key)
        if key not in self.data:
            if default is ...:
                close = difflib.get_close_matches(key, sorted(self.data), n=1, cutoff=0.6)
                hint = f" (is {close[0]!r} a misspelling of it?)" if close else ""
                raise ConfigError(f"{self._where(key)}: missing{hint}")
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

    def file(self, key: str, default: str | None = None) -> Path:
        """A file named by this config: relative to the config's own folder, never outside it.

        An absolute path is taken as written (a deployment's ``/etc/...``); a relative one may not
        climb out of the folder of the file that names it (``../`` or a symlink pointing out).
        Packaged configs name only packaged files, by name, so they have no file keys.
        """
        text = self.string(key, default)
        p = Path(text)
        if p.is_absolute():
            return p
        folder = Path(self.label).parent
        if not Path(self.label).is_file():
            raise ConfigError(f"{self._where(key)}: {text!r}: a relative path needs a config file on disk to be "
                              f"relative to (this config is {self.label!r})")
        resolved = (folder / p).resolve()
        if not resolved.is_relative_to(folder.resolve()):
            raise ConfigError(f"{self._where(key)}: {text!r} leaves the config's folder {str(folder)!r}")
        return resolved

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
    time_constant: float  # [s] first-order lag (the reversed-thruster check models it)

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
    resume_ramp_s: float = 0.5  # [s] thrust blends in over this after a neutral stretch while armed or an estimate reset
    thrust_slew_n_s: float = 1000.0  # [N/s] largest change of a thruster's commanded force while armed

    def section(self, dotted: str, required: bool = True) -> Section:
        """A validated view of one table, e.g. ``config.section("control.asmc")``."""
        s = Section(self.raw, "", self.source)
        for part in dotted.split("."):
            s = s.section(part, required=required)
        return s


def _limited(sec: Section, key: str, limit: str, default: float | None = None, *, scale: float = 1.0) -> float:
    """A number within ``LIMITS[limit]`` (× ``scale``), e.g. the mass within 0.1..1e5 kg."""
    lo, hi = LIMITS[limit]
    return sec.number(key, default, lo=lo * scale, hi=hi * scale)


def _limited_array(sec: Section, key: str, shape, limit: str, default=None, *, scale: float = 1.0) -> np.ndarray:
    a = sec.array(key, shape, default)
    lo, hi = LIMITS[limit]
    if np.any(a < lo * scale) or np.any(a > hi * scale):
        raise ConfigError(f"{sec._where(key)}: values must lie in [{lo * scale:g}, {hi * scale:g}], got {a.tolist()}")
    return a


def _vehicle_params(root: Section, name: str) -> VehicleParams:
    rb = root.section("rigid_body")
    am = root.section("added_mass")
    dm = root.section("damping")
    mass = _limited(rb, "mass_kg", "mass_kg")
    if rb.has("inertia_kg_m2"):
        if rb.has("inertia_diag_kg_m2"):
            raise ConfigError(f"{rb._where('inertia_kg_m2')}: give inertia_kg_m2 or inertia_diag_kg_m2, not both")
        inertia = rb.array("inertia_kg_m2", (3, 3))
    else:
        inertia = np.diag(rb.array("inertia_diag_kg_m2", (3,), lo=0.0, strict_lo=True))
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(0.5 * (inertia + inertia.T)) <= 0):
        raise ConfigError(f"{root.label}: rigid_body inertia must be symmetric positive definite, got {inertia.tolist()}")
    lo, hi = LIMITS["radius_of_gyration_m"]
    gyration = np.sqrt(np.diag(inertia) / mass)
    if np.any(gyration < lo) or np.any(gyration > hi):
        raise ConfigError(f"{root.label}: rigid_body inertia {np.diag(inertia).tolist()} kg·m² for {mass:g} kg is a "
                          f"radius of gyration of {gyration.round(4).tolist()} m, outside [{lo:g}, {hi:g}] m")
    rho = _limited(rb, "water_density_kg_m3", "water_density_kg_m3", 1000.0)
    volume = rb.number("volume_m3", lo=0.0, strict_lo=True)
    lo, hi = LIMITS["buoyancy_ratio"]
    if not lo <= rho * volume / mass <= hi:
        raise ConfigError(f"{rb._where('volume_m3')}: {volume:g} m³ displaces {rho * volume:g} kg of water for a "
                          f"{mass:g} kg vehicle; buoyancy / weight must lie in [{lo:g}, {hi:g}]")
    ratio = LIMITS["added_mass_ratio"][1]
    added = am.array("diag", (6,), lo=0.0)
    bound = np.r_[np.full(3, ratio * mass), np.full(3, ratio * float(np.max(np.diag(inertia))))]
    if np.any(added > bound):
        raise ConfigError(f"{am._where('diag')}: {added.tolist()} exceeds {ratio:g}× the mass (translation) "
                          f"or the largest inertia (rotation): {bound.tolist()}")
    params = VehicleParams(
        mass=mass,
        volume=volume,
        inertia=inertia,
        r_g=_limited_array(rb, "r_g_m", (3,), "offset_m"),
        r_b=_limited_array(rb, "r_b_m", (3,), "offset_m"),
        added_mass=added,
        linear_damping=_limited_array(dm, "linear_N_s_m", (6,), "linear_damping"),
        quadratic_damping=_limited_array(dm, "quadratic_N_s2_m2", (6,), "quadratic_damping"),
        rho=rho,
        g=_limited(rb, "gravity_m_s2", "gravity_m_s2", 9.81),
        name=name,
    )
    for sec in (rb, am, dm):
        sec.check_keys()
    return params


def _thrust_map(th: Section) -> ThrusterMap:
    """The thruster table: a packaged name (``config/thrusters/<name>.csv``) or a ``.csv`` file."""
    table = th.string("table", "t200_16v")
    if table.endswith(".csv"):
        return load_thruster_table(th.file("table"), name=Path(table).stem)
    packaged = sorted(e.name[:-4] for e in config_root().joinpath("thrusters").iterdir() if e.name.endswith(".csv"))
    if not _PACKAGED_NAME.fullmatch(table) or table not in packaged:
        raise ConfigError(f"{th._where('table')}: {table!r} is not a packaged thruster table ({', '.join(packaged)}); "
                          "a file of your own ends in .csv")
    return load_thruster_table(name=table)


def _thrusters(root: Section) -> ThrusterLayout:
    th = root.section("thrusters")
    raw = th.raw("positions_m")
    n = len(raw) if isinstance(raw, list) else 0
    if n == 0:
        raise ConfigError(f"{root.label}: thrusters.positions_m must be a list of [x, y, z], got {raw!r}")
    pos = _limited_array(th, "positions_m", (n, 3), "offset_m")
    axes = th.array("axes", (n, 3))
    norms = np.linalg.norm(axes, axis=1)
    if np.any(norms < 1e-9):
        raise ConfigError(f"{root.label}: thrusters.axes has a zero axis: {axes.tolist()}")
    axes = axes / norms[:, None]
    tmap = _thrust_map(th)
    scale = _limited(th, "thrust_scale", "thrust_scale", 1.0)
    if scale != 1.0:
        tmap = tmap.scaled(scale)
    lo, hi = LIMITS["thrust_n"]
    peak = (tmap.max_forward, -tmap.max_reverse)
    if not all(lo <= f <= hi for f in peak):
        raise ConfigError(f"{th._where('table')}: largest thrust forward / reverse {peak[0]:g} / {peak[1]:g} N is "
                          f"outside [{lo:g}, {hi:g}] N")
    layout = ThrusterLayout(pos, axes, tmap, _limited(th, "time_constant_s", "time_constant_s", 0.05))
    th.check_keys()
    return layout


def load_vehicle(name_or_path: str | Path = DEFAULT_VEHICLE) -> VehicleConfig:
    """Load and validate a vehicle config by packaged name or path.

    Raises
    ------
    ConfigError
        Naming the file, the dotted field and the offending value.
    """
    label, text = find_config(name_or_path, "vehicles")
    data = parse_toml(label, text)
    root = Section(data, "", label).check_keys(VEHICLE_TABLES)
    v = root.section("vehicle")
    name = v.string("name")
    v.check_keys()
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
    al.check_keys()
    control = root.section("control")
    rate = _limited(control, "rate_hz", "rate_hz", 200.0)
    ramp = control.number("resume_ramp_s", 0.5, lo=0.0, hi=10.0)
    slew = control.number("thrust_slew_n_s", 1000.0, lo=1.0, hi=1e6)
    control.check_keys({"rate_hz", "resume_ramp_s", "thrust_slew_n_s", "asmc", "smc", "pid", "isolation"})
    return VehicleConfig(name, label, params, thr, weights, groups, rate, data, ramp, slew)
