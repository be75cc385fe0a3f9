import pytest

from esail_ros.model.parameters import ModelParameters


@pytest.fixture
def free_spin_params() -> ModelParameters:
    """No deployment, no control, no thrust, two elements per tether, free space."""
    return ModelParameters(deploy_speed_m_s=0.0, thrust_n=0.0, control="off",
                           sun_gravity=False, initial_length_m=50.0, dt_s=0.001)
