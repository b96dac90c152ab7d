"""One assembly of the control core from one spec (rov_hil.runtime.assembly)."""

import numpy as np
import pytest

from rov_hil.errors import ConfigError
from rov_hil.runtime.assembly import CoreSpec, FromFirstTick, build_core


def test_the_spec_decides_controller_estimator_modes_and_clock(vehicle):
    plain = build_core(CoreSpec(controller="smc", estimator="truth", scenario="circle"), vehicle)
    assert plain.controller.name == "smc" and plain.modes is None and not isinstance(plain.reference, FromFirstTick)
    assert type(plain.estimator).__name__ == "TruthEstimator"
    wall = build_core(CoreSpec(scenario="circle", wall=True), vehicle)
    assert isinstance(wall.reference, FromFirstTick)  # a wall clock's first tick is not t = 0
    np.testing.assert_allclose(wall.reference.sample(123.4).eta, plain.reference.sample(0.0).eta)
    op = build_core(CoreSpec(operator="default", scenario="circle"), vehicle)
    assert op.modes is not None and op.trajectory_factory is not None  # AUTO follows the scenario from entry
    assert op.trajectory_factory(np.ones(6)).sample(0.0).eta[0] != plain.reference.sample(0.0).eta[0]
    paper = build_core(CoreSpec(adaptation_sign="paper"), vehicle)
    assert paper.controller.gains.adaptation_sign == -1


@pytest.mark.parametrize("spec, words", [
    (CoreSpec(adaptation_sign="sideways"), "adaptation sign"),
    (CoreSpec(estimator="kf"), "estimator"),
])
def test_bad_specs_are_named(vehicle, spec, words):
    with pytest.raises(ConfigError, match=words):
        build_core(spec, vehicle)
