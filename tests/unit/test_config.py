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


# --- misspelt keys, absurd values, paths that leave their folder --------------------------------
def write(tmp_path, text, name="v.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


@pytest.mark.parametrize("old,new,message", [
    ("mass_kg = 13.5", "mas_kg = 13.5", "mass_kg: missing (is 'mas_kg' a misspelling of it?)"),
    ("time_constant_s = 0.05", "time_constant_ms = 50", "'time_constant_ms' (did you mean 'time_constant_s'?)"),
    ("leakage = 0.0", "leakge = 0.0", "'leakge' (did you mean 'leakage'?)"),
    ("[sensors.imu]", "[sensors.imu]\nrate = 400", "'rate' (did you mean 'rate_hz'?)"),
    ("[estimator]", "[estimator]\nimu_bad = 1.0", "did you mean 'imu_bad_s'?"),
    ("[arm]", "[arm]\nik_tolerence = 1e-9", "did you mean 'ik_tolerance'?"),
    ("kd = [", "kdd = [", "kd: missing (is 'kdd' a misspelling of it?)"),
    ("[damping]", "[dampings]\n[damping]", "'dampings' (did you mean 'damping'?)"),
    ("[control.pid]", "[control.pdi]", "did you mean 'pid'?"),
])
def test_a_misspelt_vehicle_key_is_refused_with_a_suggestion(tmp_path, old, new, message):
    """Every table of the vehicle file, also those of a controller the run does not use."""
    from rov_hil.runtime.assembly import check_vehicle

    text = packaged()
    assert old in text
    with pytest.raises(ConfigError, match="unknown key|missing") as err:
        check_vehicle(load_vehicle(write(tmp_path, text.replace(old, new, 1))))
    assert message in str(err.value)


def test_every_packaged_vehicle_passes_the_full_check():
    from rov_hil.runtime.assembly import check_vehicle

    for f in config_root().joinpath("vehicles").iterdir():
        check_vehicle(load_vehicle(f.name[:-5]))


@pytest.mark.parametrize("old,new,field", [
    ("mass_kg = 13.5", "mass_kg = 1e308", "mass_kg"),
    ("mass_kg = 13.5", "mass_kg = 13500", "radius of gyration"),  # grams for kilograms
    ("volume_m3 = 0.0134", "volume_m3 = 13.4", "volume_m3"),  # litres for cubic metres: a balloon
    ("inertia_diag_kg_m2 = [0.26, 0.23, 0.37]", "inertia_diag_kg_m2 = [0.26, 0.23, 3.7e6]", "radius of gyration"),
    ("diag = [6.36, 7.12, 18.68, 0.189, 0.135, 0.222]", "diag = [6.36e4, 7.12, 18.68, 0.189, 0.135, 0.222]",
     "added_mass.diag"),
    ("quadratic_N_s2_m2 = [", "quadratic_N_s2_m2 = [1e9, ", "quadratic_N_s2_m2"),
    ("thrust_scale = 1.0", "thrust_scale = 1e5", "thrust_scale"),
    ("thrust_scale = 1.0", "thrust_scale = 1e-4", "thrust_scale"),
    ("r_b_m = [0.0, 0.0, -0.01]", "r_b_m = [0.0, 0.0, -100.0]", "r_b_m"),
    ("time_constant_s = 0.05", "time_constant_s = 500.0", "time_constant_s"),
    ("rate_hz = 200.0", "rate_hz = 1e9", "rate_hz"),
])
def test_physically_absurd_values_are_refused(tmp_path, old, new, field):
    text = packaged()
    assert old in text
    with pytest.raises(ConfigError, match=field):
        load_vehicle(write(tmp_path, text.replace(old, new, 1)))


def test_a_thruster_table_of_ones_own_is_read_from_the_vehicle_files_folder(tmp_path, monkeypatch):
    table = config_root().joinpath("thrusters", "t200_16v.csv").read_text()
    (tmp_path / "tables").mkdir()
    (tmp_path / "tables" / "mine.csv").write_text(table)
    f = write(tmp_path, packaged().replace('table = "t200_16v"', 'table = "tables/mine.csv"'))
    monkeypatch.chdir("/")  # not relative to where the command runs
    v = load_vehicle(f)
    assert v.thrusters.thrust_map.name == "mine"
    assert v.thrusters.thrust_map.max_forward == load_vehicle().thrusters.thrust_map.max_forward


@pytest.mark.parametrize("table", ["../t200_16v", "../../etc/passwd", "t200_16v/../t200_16v", "../outside.csv",
                                   "sub/../../outside.csv"])
def test_a_thruster_table_cannot_leave_its_folder(tmp_path, table):
    (tmp_path / "outside.csv").write_text("pwm_us,force_kgf\n1100,-3\n1500,0\n1900,4\n")
    (tmp_path / "cfg").mkdir()
    f = write(tmp_path / "cfg", packaged().replace('table = "t200_16v"', f'table = "{table}"'))
    with pytest.raises(ConfigError, match="thrusters.table"):
        load_vehicle(f)


def test_a_symlink_out_of_the_folder_is_refused(tmp_path):
    (tmp_path / "outside.csv").write_text(config_root().joinpath("thrusters", "t200_16v.csv").read_text())
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "link.csv").symlink_to(tmp_path / "outside.csv")
    f = write(tmp_path / "cfg", packaged().replace('table = "t200_16v"', 'table = "link.csv"'))
    with pytest.raises(ConfigError, match="leaves the config's folder"):
        load_vehicle(f)


@pytest.mark.parametrize("name", ["../vehicles/bluerov2_heavy", "../../pyproject", "a/b", ".hidden"])
def test_a_packaged_config_name_cannot_be_a_path(name):
    from rov_hil.config import find_config

    with pytest.raises(ConfigError):
        find_config(name, "sim")


def test_sim_conditions_refuse_unknown_keys_and_reversed_ranges(tmp_path):
    from firmware_sim.truth import SimConditions

    text = config_root().joinpath("sim", "paper.toml").read_text()
    with pytest.raises(ConfigError, match="is 'dampin_error' a misspelling"):
        SimConditions.load(str(write(tmp_path, text.replace("damping_error =", "dampin_error ="), "s.toml")))
    with pytest.raises(ConfigError, match="did you mean 'plant'"):
        SimConditions.load(str(write(tmp_path, text.replace("[plant]", "[plants]\n[plant]"), "s.toml")))
    with pytest.raises(ConfigError, match="did you mean 'substeps'"):
        SimConditions.load(str(write(tmp_path, text.replace("substeps = 2", "substeps = 2\nsubsteps_n = 3"), "s.toml")))
    with pytest.raises(ConfigError, match="low, high"):
        SimConditions.load(str(write(tmp_path, text.replace("[0.2, 1.0]", "[1.0, 0.2]"), "s.toml")))


def test_operator_config_refuses_an_unknown_table(tmp_path):
    from rov_hil.supervisor import load_operator_config

    text = config_root().joinpath("operator", "default.toml").read_text()
    with pytest.raises(ConfigError, match="did you mean 'failsafe'"):
        load_operator_config(write(tmp_path, text.replace("[failsafe.gcs]", "[failsafes.gcs]"), "o.toml"))
