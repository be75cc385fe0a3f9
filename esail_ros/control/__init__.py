"""Control laws (pure functions): PD attitude control, thrust, jam schedule."""

from .laws import PDLaw, SampledPD, continuous_pd, jam_schedule, thrust_command_n

__all__ = ["PDLaw", "SampledPD", "continuous_pd", "jam_schedule", "thrust_command_n"]
