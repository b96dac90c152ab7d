import numpy as np
import pytest

from rov_hil.config import config_root, load_vehicle
from rov_hil.errors import ConfigError


def packaged(name="bluerov2_heavy"):
    return config_root().joinpath("vehicles", f"{name}.toml").read_text()


def test_default_vehicle_loads_with_design_values(vehicle):
    p = vehicle.params
    assert p.mass == 13.5 and p.volume == 0.0134
    np.testing.assert_allclose(np.diag(p.inertia), [0.26, 0.23, 0.37])
    np.testing.assert_allclose(p.quadratic_damping, [141, 217, 190, 1.19, 0.47, 1.5])
    assert vehicle.thrusters.count == 8
    np.testing.assert_allclose(np.linalg.norm(vehicle.thrusters.axes, axis=1), 1.0)


def test_paper_vehicle_is_the_scaled_estimate():
    v = load_vehicle("paper_80kg")
    lam = (80 / 13.5) ** (1 / 3)
    assert v.params.mass == 80.0
    assert v.params.buoyancy > v.params.weight
    assert v.params.added_mass[0] == pytest.approx(6.36 * lam**3, rel=1e-3)
    assert v.params.inertia[2, 2] == pytest.approx(0.37 * lam**5, rel=1e-3)
    assert v.thrusters.thrust_map.max_forward == pytest.approx(51.4 * lam**2, rel=2e-3)


@pytest.mark.parametrize("old,new,field", [
    ("mass_kg = 13.5", "mass_kg = -1", "mass_kg"),
    ("mass_kg = 13.5", "mass_kg = nan", "mass_kg"),
    ("volume_m3 = 0.0134", "volume_m3 = \"big\"", "volume_m3"),
    ("inertia_diag_kg_m2 = [0.26, 0.23, 0.37]", "inertia_diag_kg_m2 = [0.26, 0.23]", "inertia_diag_kg_m2"),
    ("priority_groups = [[3, 4], [2], [5], [0, 1]]", "priority_groups = [[3, 4], [2]]", "priority_groups"),
    ("rate_hz = 200.0", "rate_hz = 0.0", "rate_hz"),
])
def test_bad_values_name_the_field(tmp_path, old, new, field):
    text = packaged()
    assert old in text
    f = tmp_path / "v.toml"
    f.write_text(text.replace(old, new))
    with pytest.raises(ConfigError, match=field):
        load_vehicle(f)


def test_unknown_vehicle_lists_the_packaged_ones():
    with pytest.raises(ConfigError, match="bluerov2_heavy"):
        load_vehicle("no_such_vehicle")


def test_invalid_toml(tmp_path):
    f = tmp_path / "v.toml"
    f.write_text("[vehicle\nname=")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_vehicle(f)
