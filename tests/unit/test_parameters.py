import numpy as np
import pytest

from rov_hil.control.factory import make_controller
from rov_hil.control.parameters import controller_parameters


@pytest.mark.parametrize("name", ["asmc", "smc", "pid"])
def test_every_gain_is_a_parameter_with_a_short_name(vehicle, name):
    params = controller_parameters(make_controller(name, vehicle))
    names = [p.name for p in params]
    assert len(names) == len(set(names))
    assert all(len(n) <= 16 and n == n.upper() for n in names)
    for p in params:
        assert p.min <= p.value <= p.max, p


def test_applying_a_parameter_changes_the_live_controller_and_keeps_rho(vehicle):
    c = make_controller("asmc", vehicle)
    c._rho = [5.0, 0.1, 0.1]
    params = {p.name: p for p in controller_parameters(c)}
    params["ASMC_KPD_Z"].apply(99.0)
    assert c.gains.k_pd[2] == 99.0 and c.gains.k_pd[0] == 40.0
    params["ASMC_C0"].apply(0.5)
    assert c.gains.adapt_gain_inv[0] == 0.5
    params["ASMC_DZ"].apply(0.02)
    assert c.gains.dead_zone == 0.02
    np.testing.assert_allclose(c.rho, [5.0, 0.1, 0.1])
